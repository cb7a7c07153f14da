"""The FMU state: fmu_src/state_codec.py alone, and through fmpy the refusal
of every state that is not this instance's to take (crafted, damaged, of the
other FMU, of other fixed parameters, inconsistent), with the instance left
bitwise as it was."""
import os
import pickle
import struct

import numpy as np
import pytest
from hypothesis import given, strategies as st

from fmi_instance import drive
from fmu_src import state_codec
from fmu_src.common import StepParams
from fmu_src.state_codec import MAGIC, StateError, decode, encode, pack, parameter_hash, unpack

pytestmark = pytest.mark.fmu

FMI_ERROR = 3
#: a plate of few modes, so that an instance starts and steps in milliseconds
SMALL = dict(NM=8, NN=4)
PARAMETERS = {"vehicle": {}, "pavement": SMALL}
H = 2 * StepParams().step


def _bits(value):
    return struct.pack("<d", value)


def _float(bits):
    return struct.unpack("<d", bits.to_bytes(8, "little"))[0]


#: scalars whose bits a careless float encoding loses (sign of zero, NaN
#: payloads, subnormals) or bends (the extremes)
AWKWARD_FLOATS = [0.0, -0.0, float("nan"), -float("nan"), _float(0x7ff0000000000001),
                  _float(0xfff8000000abcdef), float("inf"), -float("inf"), 5e-324,
                  2.225073858507201e-308, -2.2250738585072014e-308, 1.7976931348623157e308,
                  0.1, 1.0 / 3.0]


def assert_identical(decoded, original, path="tree"):
    """Same structure, same types, floats and arrays bitwise the same."""
    if isinstance(original, np.ndarray):
        assert isinstance(decoded, np.ndarray), path
        assert decoded.dtype == original.dtype.newbyteorder("="), path
        assert decoded.shape == original.shape, path
        assert decoded.tobytes() == original.astype(decoded.dtype).tobytes(), path
        return
    assert type(decoded) is type(original), path
    if isinstance(original, dict):
        assert decoded.keys() == original.keys(), path
        for key in original:
            assert_identical(decoded[key], original[key], f"{path}.{key}")
    elif isinstance(original, (list, tuple)):
        assert len(decoded) == len(original), path
        for i, (d, o) in enumerate(zip(decoded, original)):
            assert_identical(d, o, f"{path}[{i}]")
    elif isinstance(original, float):
        assert _bits(decoded) == _bits(original), path
    else:
        assert decoded == original, path


# -- the codec alone ----------------------------------------------------------------------
def _every_kind_of_value():
    floats = np.array(AWKWARD_FLOATS)
    return {
        "none": None, "flags": [True, False], "ints": (0, -7, 2 ** 70), "text": "π, ü",
        "floats": list(AWKWARD_FLOATS), "empty": ([], (), {}),
        # keys out of order: decode sorts them, and the arrays must stay in place
        "nested": {"z": {"b": (1, [2.5, None]), "a": "x"}, "a": [[], [{}]]},
        "float64": floats, "int64": np.array([[-2 ** 63, 0, 2 ** 63 - 1]]),
        "bool": np.array([True, False, True]), "scalar array": np.array(2.5),
        "no elements": np.zeros((0, 3)), "transposed": np.arange(6.0).reshape(2, 3).T,
        "big-endian": floats.astype(">f8"),
    }


def test_every_kind_of_value_round_trips_bitwise():
    tree = _every_kind_of_value()
    parameters = {"NM": 8, "E1": -0.0, "fast_kernel": False, "name": "plate"}
    state = decode(encode("Pavement", parameters, tree), "Pavement")
    assert state.fmu == "Pavement"
    assert_identical(state.parameters, parameters, "parameters")
    assert_identical(state.tree, tree)
    # decoded arrays are copies the model may step in place, not views of the bytes
    assert all(a.flags.writeable for a in state.tree.values() if isinstance(a, np.ndarray))


@given(st.lists(st.integers(0, 2 ** 64 - 1), min_size=1, max_size=8))
def test_any_float_bits_round_trip_as_scalars_and_arrays(patterns):
    values = [_float(bits) for bits in patterns]
    tree = (values, np.array(values))
    scalars, array = decode(encode("Vehicle", {}, tree), "Vehicle").tree
    assert [_bits(v) for v in scalars] == [_bits(v) for v in values]
    assert array.tobytes() == np.array(values).tobytes()


def test_encoding_is_canonical():
    tree = {"b": np.arange(3.0), "a": (1, "x")}
    reordered = {"a": (1, "x"), "b": np.arange(3.0)}
    assert encode("Vehicle", {"m": 1.0, "k": 2}, tree) == \
        encode("Vehicle", {"k": 2, "m": 1.0}, reordered)


@pytest.mark.parametrize("other", [{"m": -0.0, "k": 2}, {"m": 0.0, "k": 2.0},
                                   {"m": 0.0, "k": True}, {"m": 0.0}])
def test_parameter_hash_tells_any_difference_in_value_bits_type_or_names(other):
    parameters = {"m": 0.0, "k": 2}
    assert parameter_hash(dict(reversed(parameters.items()))) == parameter_hash(parameters)
    assert parameter_hash(other) != parameter_hash(parameters)


@pytest.mark.parametrize("tree, culprit", [
    (np.zeros(3, dtype=np.float32), "float32"), ({1: 0.0}, "key 1"), (object(), "object"),
    ([np.array(["a"])], "<U1")])
def test_what_the_format_cannot_hold_is_a_type_error(tree, culprit):
    with pytest.raises(TypeError, match=culprit):
        encode("Vehicle", {}, tree)


STATE = encode("Pavement", {"NM": 40, "E1": 2.4e9},
               {"clock": (0.5, 3, 1.25e-4), "U": np.linspace(0.0, 1.0, 5),
                "flags": np.array([True, False])})


def test_every_single_damaged_byte_is_refused():
    for position in range(len(STATE)):
        for mask in (0x01, 0x80):
            damaged = bytearray(STATE)
            damaged[position] ^= mask
            with pytest.raises(StateError):
                decode(bytes(damaged), "Pavement")


@pytest.mark.parametrize("where", ["header", "data", "checksum"])
def test_damage_after_the_framing_is_named_corruption(where):
    offset = {"header": STATE.index(b'{"parameters"') + 20, "data": len(STATE) - 33,
              "checksum": len(STATE) - 1}[where]
    damaged = bytearray(STATE)
    damaged[offset] ^= 0x04
    with pytest.raises(StateError, match="corrupted: its checksum does not match"):
        decode(bytes(damaged), "Pavement")


def test_every_truncation_is_refused_as_truncated():
    for length in range(len(STATE)):
        with pytest.raises(StateError, match="truncated"):
            decode(STATE[:length], "Pavement")


@pytest.mark.parametrize("data, problem", [
    (pickle.dumps({"signals": [0.0]}), "not an FMU state of vrcosim"),
    (b"", "truncated"),
    (MAGIC + struct.pack("<I", 2) + STATE[len(MAGIC) + 4:],
     "unknown format version 2 (this FMU reads version 1)"),
    (STATE + b"\0", "1 bytes after its end"),
    (encode("Vehicle", {}, None), "a state of Vehicle.fmu, this is Pavement.fmu"),
])
def test_foreign_bytes_are_refused_naming_why(data, problem):
    with pytest.raises(StateError, match=problem.replace("(", r"\(").replace(")", r"\)")):
        decode(data, "Pavement")


def test_a_state_of_other_parameters_is_refused_naming_the_first_difference():
    with pytest.raises(StateError, match=r"NM = 40 in the state, 50 here"):
        decode(STATE, "Pavement", {"NM": 50, "E1": 2.4e9})
    with pytest.raises(StateError, match=r"E1 = 2400000000.0 in the state, -0.0 here"):
        decode(STATE, "Pavement", {"NM": 40, "E1": -0.0})
    with pytest.raises(StateError, match=r"it has no h1"):
        decode(STATE, "Pavement", {"NM": 40, "E1": 2.4e9, "h1": 0.1})
    assert decode(STATE, "Pavement", {"NM": 40, "E1": 2.4e9}).parameters["NM"] == 40


def _framed(header, data=b"", parameters=None):
    """A state with a correct checksum around ``header`` (JSON text or data)."""
    parameters = {} if parameters is None else parameters
    text = header if isinstance(header, bytes) else state_codec._canonical_json(header)
    return pack("Pavement", parameter_hash(parameters), text, data)


def _array(dtype="float64", shape=(2,), offset=0):
    return {"array": {"dtype": dtype, "shape": list(shape), "offset": offset}}


def _header(tree, parameters=None):
    return {"parameters": {"dict": parameters or {}}, "tree": tree}


F8 = np.arange(2.0).tobytes()


@pytest.mark.parametrize("header, data, problem", [
    (b"{not json", b"", "not ASCII JSON"),
    (b'{"parameters": {"dict": {}}, "tree": 1.5}', b"", "JSON number 1.5"),
    (b'{"parameters": {"dict": {}}, "tree": NaN}', b"", "JSON NaN"),
    (b'{"parameters": {"dict": {}}, "tree": 1, "tree": 2}', b"", "repeats a key"),
    (b"[" * 100000 + b"]" * 100000, b"", "inconsistent"),
    ({"tree": None}, b"", "not an object of parameters and tree"),
    (_header({"pickle": "cos\nsystem"}), b"", "'pickle' holding a string is not a value"),
    (_header({"float": "0x1p-3"}), b"", "not 16 lower-case hex digits"),
    (_header({"dict": {"b": 1, "a": 2}}), b"", "keys are not in sorted order"),
    (_header(_array("float32")), F8, "dtype 'float32' is not one of"),
    (_header(_array(shape=(3,))), F8, "runs past the data section"),
    (_header(_array(shape=(-1,))), F8, "is not a list of counts"),
    (_header(_array(offset=8)), F8, "array offset 8, the data section's next array starts at 0"),
    (_header(_array(shape=(1,))), F8, "8 bytes of the data section belong to no array"),
    (_header(_array("bool")), b"\x01\x02", "bool array holds bytes other than 0 and 1"),
    (_header(None, {"NM": 8}), b"", "parameter values do not match its parameter hash"),
    (_header(None, {"NM": _array(shape=(0,))}), b"", "not a dictionary of scalars"),
])
def test_an_intact_but_inconsistent_header_is_refused_naming_why(header, data, problem):
    with pytest.raises(StateError, match=problem.replace("(", r"\(").replace(")", r"\)")):
        decode(_framed(header, data), "Pavement")


def test_the_framing_helper_builds_what_encode_builds():
    """So the inconsistent headers above differ from a good state only where
    they say."""
    tree = {"U": np.arange(2.0)}
    header = _header({"dict": {"U": _array()}})
    assert _framed(header, F8) == encode("Pavement", {}, tree)
    name, digest, text, data = unpack(STATE)
    assert (name, digest) == (b"Pavement", parameter_hash({"NM": 40, "E1": 2.4e9}))
    assert bytes(text).startswith(b'{"parameters"') and len(data) == 5 * 8 + 2


# -- through the FMU --------------------------------------------------------------------
def _started(instance, name, **changes):
    return instance(name).start({**PARAMETERS[name], **changes})


def _refused(inst, call, *args, problem):
    """``call`` fails with fmi2Error and the log names ``problem`` at fmi2Error."""
    assert inst.failing(call, *args) == FMI_ERROR
    errors = [text for status, _, text in inst.messages if status == FMI_ERROR]
    assert any(problem in text for text in errors), inst.log_text()


def _serialized(inst):
    state = inst.fmu.getFMUstate()
    try:
        return inst.fmu.serializeFMUstate(state)
    finally:
        inst.fmu.freeFMUstate(state)


def _twins(instance, name, steps=3):
    """Two instances started and stepped alike: one to offer bad states to,
    one untouched to compare with."""
    pair = [_started(instance, name) for _ in range(2)]
    for inst in pair:
        drive(inst, name, 0.0, steps, H)
    return pair


def _assert_unchanged(inst, twin, name, t0, steps=4):
    np.testing.assert_array_equal(drive(inst, name, t0, steps, H),
                                  drive(twin, name, t0, steps, H))


@pytest.mark.parametrize("gadget", ["os.system", "open"])
def test_a_crafted_pickle_runs_nothing(instance, tmp_path, gadget):
    class Payload:
        def __init__(self, path):
            self.path = path

        def __reduce__(self):
            if gadget == "os.system":
                return os.system, (f"touch '{self.path}'",)
            return open, (str(self.path), "w")

    # the payload is live: unpickled, it makes its file
    control = tmp_path / "control"
    pickle.loads(pickle.dumps(Payload(control)))
    assert control.exists()

    target = tmp_path / "target"
    inst = _started(instance, "pavement")
    _refused(inst, "deSerializeFMUstate", pickle.dumps(Payload(target)),
             problem="deSerializeFMUstate: not an FMU state of vrcosim")
    assert not target.exists()


def _flip(offset_of):
    def damage(data):
        damaged = bytearray(data)
        damaged[offset_of(data)] ^= 0x10
        return bytes(damaged)
    return damage


CORRUPTED = "the state is corrupted: its checksum does not match"
DAMAGE = {
    "magic": (_flip(lambda d: 3), "not an FMU state of vrcosim"),
    "header": (_flip(lambda d: d.index(b'"tree"') + 10), CORRUPTED),
    "data": (_flip(lambda d: len(d) - 40), CORRUPTED),
    "checksum": (_flip(lambda d: len(d) - 1), CORRUPTED),
    "truncated": (lambda d: d[:len(d) // 2], "the state is truncated"),
}


@pytest.mark.parametrize("name", ["vehicle", "pavement"])
@pytest.mark.parametrize("damage", sorted(DAMAGE))
def test_damaged_bytes_are_refused_and_change_nothing(instance, name, damage):
    inst, twin = _twins(instance, name)
    damaged = DAMAGE[damage][0](_serialized(inst))
    drive(inst, name, 3 * H, 2, H)
    drive(twin, name, 3 * H, 2, H)
    _refused(inst, "deSerializeFMUstate", damaged,
             problem=f"deSerializeFMUstate: {DAMAGE[damage][1]}")
    _assert_unchanged(inst, twin, name, 5 * H)


def test_the_other_fmus_state_is_refused_and_nothing_of_it_applied(instance):
    # the vehicle's own step differs: the pavement taking it would step otherwise
    vehicle = _started(instance, "vehicle", step=StepParams().step / 2)
    drive(vehicle, "vehicle", 0.0, 3, H)
    inst, twin = _twins(instance, "pavement")
    _refused(inst, "deSerializeFMUstate", _serialized(vehicle),
             problem="a state of Vehicle.fmu, this is Pavement.fmu")
    state = vehicle.fmu.getFMUstate()
    _refused(inst, "setFMUstate", state, problem="a state of Vehicle.fmu, this is Pavement.fmu")
    vehicle.fmu.freeFMUstate(state)
    assert inst.get("step")[0] == StepParams().step
    _assert_unchanged(inst, twin, "pavement", 3 * H)


@pytest.mark.parametrize("changes, problem", [
    (dict(NM=9), "NM = 9 in the state, 8 here"),
    (dict(E1=2.5e9), "E1 = 2500000000.0 in the state, 2400000000.0 here")])
def test_a_state_of_other_fixed_parameters_is_refused_naming_the_first(instance, changes,
                                                                       problem):
    other = _started(instance, "pavement", **changes)
    drive(other, "pavement", 0.0, 3, H)
    inst, twin = _twins(instance, "pavement")
    assert inst.get("E1")[0] == 2.4e9       # the default the message above names
    restored = inst.fmu.deSerializeFMUstate(_serialized(other))
    _refused(inst, "setFMUstate", restored, problem=problem)
    inst.fmu.freeFMUstate(restored)
    in_memory = other.fmu.getFMUstate()
    _refused(inst, "setFMUstate", in_memory, problem=problem)
    other.fmu.freeFMUstate(in_memory)
    _assert_unchanged(inst, twin, "pavement", 3 * H)


def _set(path, value):
    """A change to a decoded state tree: the entry at ``path`` becomes
    ``value(entry)``."""
    def change(tree):
        *parents, last = path
        for key in parents:
            tree = tree[key]
        tree[last] = value(tree[last])
    return change


def _nan_at_first(array):
    array = array.copy()
    array.flat[0] = np.nan
    return array


#: intact states (a correct checksum) whose content does not fit the instance
MISFITS = {
    # Pavement.fmu's model state is the fused stepper's own (Pavement.get_state
    # with exact=True): the modes' interleaved array Y (NM, 6, NN) and the
    # pending accept's load factors
    "modal arrays of another mode count": (
        _set(("model", "fused", "Y"), lambda Y: np.zeros((9, 6, 4))),
        "state.model.fused.Y is a float64 array of shape (9, 6, 4), a float64 array of "
        "shape (8, 6, 4) here"),
    "modal arrays of another dtype": (
        _set(("model", "fused", "Y"), lambda Y: Y.astype(np.int64)),
        "state.model.fused.Y is a int64 array"),
    "a NaN in the model of a healthy state": (
        _set(("model", "fused", "Y"), _nan_at_first),
        "state.model.fused.Y[0, 0, 0] = nan is not finite"),
    "a pending load of another shape": (
        _set(("model", "fused", "load_x"), lambda L: L[:, :-1]),
        "state.model.fused.load_x is a float64 array of shape (4, 7), a float64 array of "
        "shape (4, 8) here"),
    "a NaN in the previous inputs": (
        _set(("prev",), _nan_at_first), "state.prev[0, 0] = nan is not finite"),
    "an output of a healthy state is inf": (
        _set(("signals",), lambda s: np.concatenate([s[:-1], [np.inf]])),
        "state.outputs[26] = inf is not finite"),
    "one signal short": (_set(("signals",), lambda s: s[:-1]), "state.signals is a float64 "
                         "array of shape (42,), a float64 array of shape (43,) here"),
    "a negative step count": (_set(("clock",), lambda c: (c[0], -1, c[2])), "state.clock"),
    "a clock of an int time": (_set(("clock",), lambda c: (0, c[1], c[2])),
                               "state.clock[0] is a int, a float here"),
    "a missing entry": (lambda tree: tree.pop("failure"), "state lacks 'failure'"),
    "the model started without previous inputs": (_set(("prev",), lambda p: None),
                                                    "state.prev is None, but the model"),
}


@pytest.mark.parametrize("misfit", sorted(MISFITS))
def test_an_intact_state_that_does_not_fit_is_refused_and_changes_nothing(instance, misfit):
    inst, twin = _twins(instance, "pavement")
    fmu, parameters, tree = decode(_serialized(inst), "Pavement")
    change, problem = MISFITS[misfit]
    change(tree)
    drive(inst, "pavement", 3 * H, 2, H)
    drive(twin, "pavement", 3 * H, 2, H)
    restored = inst.fmu.deSerializeFMUstate(encode(fmu, parameters, tree))
    _refused(inst, "setFMUstate", restored, problem=f"setFMUstate: {problem}")
    inst.fmu.freeFMUstate(restored)
    _assert_unchanged(inst, twin, "pavement", 5 * H)


@pytest.mark.parametrize("name", ["vehicle", "pavement"])
def test_a_serialized_state_starts_an_instance_not_yet_initialized(instance, name):
    """The model is built for the state in setFMUstate (the host resumes a
    saved run in a new instance that has its parameters but never started)."""
    source = _started(instance, name)
    drive(source, name, 0.0, 3, H)
    data = _serialized(source)
    fresh = instance(name).start(PARAMETERS[name], exit=False)
    restored = fresh.fmu.deSerializeFMUstate(data)
    fresh.fmu.setFMUstate(restored)
    fresh.fmu.freeFMUstate(restored)
    np.testing.assert_array_equal(drive(fresh, name, 3 * H, 4, H),
                                  drive(source, name, 3 * H, 4, H))
