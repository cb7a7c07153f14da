"""What an FMU's loader needs to know of a Python interpreter, three lines:
its major.minor version, its shared libpython (empty when it has none) and
its full version. Run as ``python -I python_query.py`` by vrcosim build
(master/export/build.py) and, when VRCOSIM_FMU_PYTHON names another interpreter, by
the FMU's loader (fmu_src/native/fmu_loader.c)."""
import os
import sys
import sysconfig


def shared_libpython():
    """Path of the interpreter's libpython, or "" for a static build."""
    if not sysconfig.get_config_var("Py_ENABLE_SHARED"):
        return ""
    name = sysconfig.get_config_var("INSTSONAME") or sysconfig.get_config_var("LDLIBRARY")
    for folder in (sysconfig.get_config_var("LIBDIR"), os.path.join(sys.base_prefix, "lib")):
        path = os.path.join(folder or "", name or "")
        if name and os.path.exists(path):
            return os.path.realpath(path)
    return ""


if __name__ == "__main__":
    print("%d.%d" % sys.version_info[:2])
    print(shared_libpython())
    print(sys.version.split()[0])
