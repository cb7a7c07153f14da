"""What the compiled (numba) loops of the vehicle and the pavement share:
numba's import, which may fail, and the fingerprint of the Python law
functions they compile, which their on-disk cache is keyed on (numba only
watches the file of the compiled function itself)."""
import hashlib


def import_numba():
    """(numba, None), or (None, the exception) when it does not import (not
    installed, or a broken install): the callers fall back to numpy."""
    try:
        import numba
        import numba.extending
        return numba, None
    except Exception as exc:
        return None, exc


def code_fingerprint(functions):
    """A hash of the functions' code (bytecode, constants, names): not of
    their source, which a module loaded from an FMU's deleted temporary
    folder no longer has."""
    h = hashlib.sha256()
    for f in functions:
        code = f.__code__
        h.update(code.co_code)
        h.update(repr((code.co_consts, code.co_names, code.co_varnames)).encode())
    return h.hexdigest()
