"""The serialized FMU state: data, never code.

fmi2DeSerializeFMUstate is handed bytes from outside the FMU, so reading them
must not run anything they say (no pickle, no eval) and must tell a state of
this FMU from anything else. Layout, integers little-endian:

    MAGIC                       the bytes b"vrcosim FMU state\\n"
    version                     uint32, FORMAT_VERSION
    name                        uint16 length, then UTF-8: the FMU's model name
    parameter hash              32 bytes: parameter_hash() of the fixed parameters
    header                      uint64 length, then canonical JSON (ASCII):
                                {"parameters": <value>, "tree": <value>}
    data                        uint64 length, then the arrays' bytes
    checksum                    32 bytes: SHA-256 of every byte before it

A <value> in the header is JSON's own null, true/false, integer, string or
list (a Python list), or an object with one key saying what it holds:
{"float": 16 hex digits, the IEEE 754 binary64 bits, sign first} (bitwise,
NaN payloads included), {"tuple": [...]}, {"dict": {string: <value>}} (keys
in sorted order), {"array": {"dtype": "float64" | "int64" | "bool", "shape":
[...], "offset": n}}: C-order little-endian bytes at byte n of the data, the
arrays back to back in the header's order and filling it exactly.

Only the standard library and numpy: this module travels inside each FMU.
"""
import hashlib
import json
import math
import re
import struct
from typing import NamedTuple

import numpy as np

MAGIC = b"vrcosim FMU state\n"
FORMAT_VERSION = 1
_VERSION = struct.Struct("<I")
_NAME_LENGTH = struct.Struct("<H")
_SECTION_LENGTH = struct.Struct("<Q")
_DIGEST_SIZE = hashlib.sha256().digest_size
_FLOAT_BITS = struct.Struct(">d")
_FLOAT_HEX = re.compile(r"[0-9a-f]{16}")
#: dtype name in the header -> the dtype of its bytes in the data section
ARRAY_DTYPES = {"float64": np.dtype("<f8"), "int64": np.dtype("<i8"), "bool": np.dtype("|b1")}


class StateError(ValueError):
    """Bytes or a state tree that are not a usable FMU state; the message says why."""


class State(NamedTuple):
    """An FMU state: whose it is, the fixed parameters it was taken with
    (name -> value) and the rest of it (``tree``)."""
    fmu: str
    parameters: dict
    tree: object


class Array(NamedTuple):
    """Layout of an array: its dtype name (a key of ARRAY_DTYPES) and shape."""
    dtype: str
    shape: tuple


class Maybe(NamedTuple):
    """Layout of a value that is None or has ``layout``."""
    layout: object


# -- values <-> JSON --------------------------------------------------------------------
def _kind(value, path):
    """The codec's name for the type of ``value``; TypeError for any other type."""
    # bool before int: bool is an int subclass, and the two must not merge
    for kind in (type(None), bool, int, float, str, list, tuple, dict, np.ndarray):
        if isinstance(value, kind):
            return kind
    raise TypeError(f"{path}: an FMU state cannot hold {type(value).__name__}")


def _array_dtype_name(array, path):
    name = array.dtype.newbyteorder("=").name
    if name not in ARRAY_DTYPES:
        raise TypeError(f"{path}: arrays of dtype {array.dtype} cannot be serialized "
                        f"(only {', '.join(ARRAY_DTYPES)})")
    return name


def _float_hex(value):
    return _FLOAT_BITS.pack(value).hex()


def _to_json(value, chunks, path):
    """``value`` as JSON data; arrays' bytes are appended to ``chunks``
    (None: arrays not allowed) and their offsets follow that order."""
    kind = _kind(value, path)
    if kind is float:
        return {"float": _float_hex(value)}
    if kind in (type(None), bool, int, str):
        return value
    if kind is list:
        return [_to_json(v, chunks, f"{path}[{i}]") for i, v in enumerate(value)]
    if kind is tuple:
        return {"tuple": [_to_json(v, chunks, f"{path}[{i}]") for i, v in enumerate(value)]}
    if kind is dict:
        for key in value:
            if not isinstance(key, str):
                raise TypeError(f"{path}: dictionary key {key!r} is not a string")
        # sorted, so that equal trees give equal bytes and the arrays' offsets
        # follow the order in which decode meets them
        return {"dict": {key: _to_json(value[key], chunks, f"{path}.{key}")
                         for key in sorted(value)}}
    if chunks is None:
        raise TypeError(f"{path}: arrays are not allowed here")
    name = _array_dtype_name(value, path)
    raw = np.ascontiguousarray(value, dtype=ARRAY_DTYPES[name]).tobytes()
    offset = sum(len(chunk) for chunk in chunks)
    chunks.append(raw)
    return {"array": {"dtype": name, "shape": list(value.shape), "offset": offset}}


def _canonical_json(data):
    return json.dumps(data, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False).encode("ascii")


def _inconsistent(path, problem):
    return StateError(f"the header is inconsistent: {path}: {problem}")


class _Reader:
    """Turns header JSON back into values, reading arrays from ``data`` in order."""

    def __init__(self, data):
        self.data = data
        self.position = 0

    def value(self, node, path):
        if node is None or isinstance(node, (bool, int, str)):
            return node
        if isinstance(node, list):
            return [self.value(v, f"{path}[{i}]") for i, v in enumerate(node)]
        if not (isinstance(node, dict) and len(node) == 1):
            raise _inconsistent(path, f"{_describe_json(node)} is not a value of this format")
        (tag, content), = node.items()
        if tag == "float":
            if not (isinstance(content, str) and _FLOAT_HEX.fullmatch(content)):
                raise _inconsistent(path, f"float {content!r} is not 16 lower-case hex digits")
            return _FLOAT_BITS.unpack(bytes.fromhex(content))[0]
        if tag == "tuple" and isinstance(content, list):
            return tuple(self.value(v, f"{path}[{i}]") for i, v in enumerate(content))
        if tag == "dict" and isinstance(content, dict):
            if list(content) != sorted(content):
                raise _inconsistent(path, "dictionary keys are not in sorted order")
            return {key: self.value(v, f"{path}.{key}") for key, v in content.items()}
        if tag == "array" and isinstance(content, dict):
            return self.array(content, path)
        raise _inconsistent(path, f"{tag!r} holding {_describe_json(content)} is not a value "
                                  "of this format")

    def array(self, ref, path):
        if set(ref) != {"dtype", "shape", "offset"}:
            raise _inconsistent(path, "an array reference has the keys dtype, shape and "
                                      f"offset, not {sorted(ref)}")
        name, shape, offset = ref["dtype"], ref["shape"], ref["offset"]
        if name not in ARRAY_DTYPES:
            raise _inconsistent(path, f"array dtype {name!r} is not one of "
                                      f"{', '.join(ARRAY_DTYPES)}")
        if not (isinstance(shape, list) and all(_is_count(n) for n in shape)):
            raise _inconsistent(path, f"array shape {shape!r} is not a list of counts")
        if not _is_count(offset) or offset != self.position:
            raise _inconsistent(path, f"array offset {offset!r}, the data section's next "
                                      f"array starts at {self.position}")
        dtype = ARRAY_DTYPES[name]
        size = math.prod(shape) * dtype.itemsize
        if offset + size > len(self.data):
            raise _inconsistent(path, f"a {name} array of shape {tuple(shape)} ({size} bytes "
                                      f"at {offset}) runs past the data section "
                                      f"({len(self.data)} bytes)")
        raw = self.data[offset:offset + size]
        if dtype.kind == "b" and np.frombuffer(raw, dtype=np.uint8).max(initial=0) > 1:
            raise _inconsistent(path, "a bool array holds bytes other than 0 and 1")
        self.position += size
        # a native copy: writeable, aligned, and not tied to the caller's bytes
        return np.frombuffer(raw, dtype=dtype).astype(dtype.newbyteorder("=")).reshape(shape)


def _is_count(n):
    return type(n) is int and n >= 0


def _describe_json(node):
    return {dict: "an object", list: "a list", str: "a string"}.get(type(node), repr(node))


def _refuse_json_constant(name):
    raise StateError(f"the header is inconsistent: JSON {name} is not a value of this format")


def _refuse_json_fraction(text):
    raise StateError(f"the header is inconsistent: JSON number {text} (floats are written "
                     "as their bits)")


def _unique_keys(pairs):
    keys = [key for key, _ in pairs]
    if len(set(keys)) != len(keys):
        raise StateError("the header is inconsistent: an object repeats a key")
    return dict(pairs)


# -- parameters ---------------------------------------------------------------------------
def parameter_hash(parameters):
    """SHA-256 (32 bytes) of the fixed parameters (name -> bool, int, float or
    str): canonical, so bitwise equal values under the same names give equal
    hashes in any order."""
    return hashlib.sha256(_canonical_json(_to_json(parameters, None, "parameters"))).digest()


def _identical(a, b):
    """Same type and, for floats, the same bits (0.0 is not -0.0; a NaN is
    itself). Run per parameter on every restore, so == does most of it."""
    if type(a) is not type(b):
        return False
    if type(a) is not float:
        return a == b
    if a == b:
        return a != 0.0 or math.copysign(1.0, a) == math.copysign(1.0, b)
    return a != a and _float_hex(a) == _float_hex(b)


def check_parameters(found, expected):
    """Raise StateError naming the first parameter (in ``expected``'s order)
    whose value in ``found`` (the state's) is not bitwise the same, then one
    that only the state has."""
    opening = "the state was taken with other fixed parameters"
    for name, here in expected.items():
        if name not in found:
            raise StateError(f"{opening}: it has no {name} ({here!r} here)")
        if not _identical(found[name], here):
            raise StateError(f"{opening}: {name} = {found[name]!r} in the state, {here!r} here")
    for name in found:
        if name not in expected:
            raise StateError(f"{opening}: it has {name}, which this FMU does not have")


def check_fmu(found, expected):
    """Raise StateError unless the state (of FMU ``found``) is one of FMU ``expected``."""
    if found != expected:
        raise StateError(f"a state of {found}.fmu, this is {expected}.fmu")


# -- bytes ------------------------------------------------------------------------------
def pack(fmu_name, parameter_digest, header, data):
    """The framed bytes of a state: name, parameter hash, header and data
    sections, checksum; encode's last step (tests use it to frame altered headers)."""
    name = fmu_name.encode("utf-8")
    parts = [MAGIC, _VERSION.pack(FORMAT_VERSION), _NAME_LENGTH.pack(len(name)), name,
             parameter_digest, _SECTION_LENGTH.pack(len(header)), header,
             _SECTION_LENGTH.pack(len(data)), data]
    checksum = hashlib.sha256()
    for part in parts:
        checksum.update(part)
    return b"".join(parts + [checksum.digest()])


def unpack(data):
    """(name, parameter hash, header, data) of framed bytes: the name and
    hash as bytes, header and data as memoryviews of ``data``; StateError
    if they are not one whole, intact state of this format."""
    view = memoryview(data).cast("B")
    head = bytes(view[:len(MAGIC)])
    if head != MAGIC:
        if len(head) < len(MAGIC) and MAGIC.startswith(head):
            raise StateError(f"the state is truncated: its {len(view)} bytes end inside "
                             "the magic bytes")
        raise StateError("not an FMU state of vrcosim: it does not begin with "
                         f"{MAGIC!r}")
    position = len(MAGIC)

    def take(size, what):
        nonlocal position
        if position + size > len(view):
            raise StateError(f"the state is truncated: its {len(view)} bytes end inside "
                             f"its {what}")
        position += size
        return view[position - size:position]

    def take_sized(length_format, what):
        (size,) = length_format.unpack(take(length_format.size, f"{what} length"))
        return take(size, what)

    (version,) = _VERSION.unpack(take(_VERSION.size, "format version"))
    if version != FORMAT_VERSION:
        raise StateError(f"unknown format version {version} (this FMU reads version "
                         f"{FORMAT_VERSION})")
    name = bytes(take_sized(_NAME_LENGTH, "name"))
    digest = bytes(take(_DIGEST_SIZE, "parameter hash"))
    header = take_sized(_SECTION_LENGTH, "header")
    body = take_sized(_SECTION_LENGTH, "data section")
    end = position
    checksum = bytes(take(_DIGEST_SIZE, "checksum"))
    if position != len(view):
        raise StateError(f"the state has {len(view) - position} bytes after its end "
                         "(corrupted, or more than one state)")
    if hashlib.sha256(view[:end]).digest() != checksum:
        raise StateError("the state is corrupted: its checksum does not match its content")
    return name, digest, header, body


def encode(fmu_name, parameters, tree):
    """The bytes of a state: ``parameters`` (name -> scalar) and ``tree``
    (None, bool, int, float, str, lists, tuples, dicts with string keys and
    float64 / int64 / bool arrays); TypeError for anything else."""
    chunks = []
    header = {"parameters": _to_json(parameters, None, "parameters"),
              "tree": _to_json(tree, chunks, "tree")}
    return pack(fmu_name, parameter_hash(parameters), _canonical_json(header),
                b"".join(chunks))


def decode(data, expected_name, expected_parameters=None):
    """The State in ``data`` (bytes from encode), if it is a whole, intact
    state of FMU ``expected_name``, taken with ``expected_parameters`` when
    given (values, not a hash: a difference is named); else StateError."""
    name, digest, header, body = unpack(data)
    try:
        name = str(name, "utf-8")
    except UnicodeDecodeError:
        raise StateError("the state's FMU name is not UTF-8") from None
    check_fmu(name, expected_name)
    try:
        content = json.loads(str(header, "ascii"), parse_float=_refuse_json_fraction,
                             parse_constant=_refuse_json_constant,
                             object_pairs_hook=_unique_keys)
    except StateError:
        raise
    except (ValueError, RecursionError) as exc:
        raise StateError(f"the header is inconsistent: it is not ASCII JSON ({exc})") from None
    if not (isinstance(content, dict) and set(content) == {"parameters", "tree"}):
        raise StateError("the header is inconsistent: it is not an object of parameters "
                         "and tree")
    reader = _Reader(body)
    try:
        parameters = _Reader(b"").value(content["parameters"], "parameters")
        tree = reader.value(content["tree"], "tree")
    except RecursionError:
        raise StateError("the header is inconsistent: it is nested too deeply") from None
    if not isinstance(parameters, dict) or any(
            type(v) not in (bool, int, float, str) for v in parameters.values()):
        raise StateError("the header is inconsistent: the parameters are not a dictionary "
                         "of scalars")
    if parameter_hash(parameters) != digest:
        raise StateError("the header is inconsistent: its parameter values do not match "
                         "its parameter hash")
    if reader.position != len(body):
        raise StateError(f"the header is inconsistent: {len(body) - reader.position} bytes "
                         "of the data section belong to no array")
    if expected_parameters is not None:
        check_parameters(parameters, expected_parameters)
    return State(name, parameters, tree)


# -- checks of a state tree -----------------------------------------------------------------
def layout(tree):
    """What check_layout expects of a tree like ``tree``: arrays become
    Array(dtype, shape), other leaves their type; containers stay."""
    kind = _kind(tree, "tree")
    if kind is np.ndarray:
        return Array(_array_dtype_name(tree, "tree"), tree.shape)
    if kind is dict:
        return {key: layout(value) for key, value in tree.items()}
    if kind in (list, tuple):
        return kind(layout(value) for value in tree)
    return kind


def _describe(value):
    if isinstance(value, np.ndarray):
        return f"a {value.dtype} array of shape {value.shape}"
    return "None" if value is None else f"a {type(value).__name__}"


def _describe_layout(expected):
    if isinstance(expected, Array):
        return f"a {expected.dtype} array of shape {tuple(expected.shape)}"
    if isinstance(expected, Maybe):
        return f"None or {_describe_layout(expected.layout)}"
    if isinstance(expected, type):
        return "None" if expected is type(None) else f"a {expected.__name__}"
    if isinstance(expected, dict):
        return "a dict"
    return f"a {type(expected).__name__} of {len(expected)} items"


def check_layout(value, expected, path):
    """Raise StateError (naming ``path``) unless ``value`` has the layout
    ``expected``: a type (exactly: a bool is no int, an int no float), an
    Array, Maybe(layout), or a dict / list / tuple of layouts (same keys,
    same length)."""
    if isinstance(expected, Maybe):
        if value is not None:
            check_layout(value, expected.layout, path)
        return
    if isinstance(expected, Array):
        ok = (isinstance(value, np.ndarray) and value.dtype == np.dtype(expected.dtype)
              and value.shape == tuple(expected.shape))
    elif isinstance(expected, type):
        ok = type(value) is expected
    else:
        ok = type(value) is type(expected)
        if ok and isinstance(expected, dict):
            differing = sorted(value.keys() ^ expected.keys())
            if differing:
                key = differing[0]
                raise StateError(f"{path} lacks {key!r}" if key in expected else
                                 f"{path} has {key!r}, which a state here does not have")
        elif ok:
            ok = len(value) == len(expected)
    if not ok:
        raise StateError(f"{path} is {_describe(value)}, {_describe_layout(expected)} "
                         "here")
    if isinstance(expected, dict):
        for key, item in expected.items():
            check_layout(value[key], item, f"{path}.{key}")
    elif isinstance(expected, (list, tuple)) and not isinstance(expected, (Array, Maybe)):
        for i, (v, item) in enumerate(zip(value, expected)):
            check_layout(v, item, f"{path}[{i}]")


def check_finite(tree, path):
    """Raise StateError naming the first float or float array in ``tree``
    that is not finite."""
    if isinstance(tree, dict):
        for key, value in tree.items():
            check_finite(value, f"{path}.{key}")
    elif isinstance(tree, (list, tuple)):
        for i, value in enumerate(tree):
            check_finite(value, f"{path}[{i}]")
    elif isinstance(tree, np.ndarray):
        # the sum first: one reduction, the element test only when it fails
        if (tree.dtype.kind == "f" and not math.isfinite(np.add.reduce(tree, axis=None))
                and not np.isfinite(tree).all()):
            index = tuple(int(i) for i in np.argwhere(~np.isfinite(tree))[0])
            raise StateError(f"{path}{list(index)} = {float(tree[index])!r} is not finite")
    elif isinstance(tree, float) and not math.isfinite(tree):
        raise StateError(f"{path} = {tree!r} is not finite")
