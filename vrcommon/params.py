"""Parameter specifications: one place for name, default, unit, range and doc.

A model's parameters are a frozen dataclass whose fields are made with
:func:`spec`. :func:`validate` checks every field against its spec on
construction, so no half-built or non-physical parameter set exists. The same
metadata feeds the FMI model descriptions (unit, description) and the CLI.
"""
import dataclasses
import math

from .errors import ParameterError


#: the range of fmi2Integer (a C int, 32 bits on every FMI platform)
FMI_INTEGER_MIN, FMI_INTEGER_MAX = -2**31, 2**31 - 1


def spec(default, unit, description, low=None, high=None, low_open=False, high_open=False,
         kind=float, names=None):
    """A dataclass field carrying unit, description and the allowed range.

    ``low``/``high`` bound the value (inclusive unless ``*_open``); ``kind`` is
    float, int, bool or str (a string: any text, e.g. a file's path).
    ``names`` ({name: int}, kind int only) are words the value may also be
    given as (``road = "file"`` for 2); the value stays the integer.
    """
    meta = dict(unit=unit, description=description, low=low, high=high,
                low_open=low_open, high_open=high_open, kind=kind, names=names or {})
    return dataclasses.field(default=default, metadata=meta)


def describe_range(meta):
    """Human-readable allowed range, e.g. '> 0', '[0, 0.5)'."""
    low, high = meta["low"], meta["high"]
    if meta["kind"] is bool:
        return "true or false"
    if meta["kind"] is str:
        return "a string"
    if meta.get("names"):
        words = ", ".join(f"{value} {name}" for name, value in meta["names"].items())
        return f"one of {words}"
    if low is not None and high is not None:
        left = "(" if meta["low_open"] else "["
        right = ")" if meta["high_open"] else "]"
        return f"in {left}{low}, {high}{right}"
    if low is not None:
        return ("> " if meta["low_open"] else ">= ") + str(low)
    if high is not None:
        return ("< " if meta["high_open"] else "<= ") + str(high)
    return "finite"


def check_value(name, value, meta):
    """Coerce ``value`` to the field's kind and check its range; return it.

    Raises ParameterError naming the parameter, its value and the allowed range.
    """
    kind = meta["kind"]
    unit = f" {meta['unit']}" if meta["unit"] not in ("", "1") else ""
    if kind is bool:
        if isinstance(value, (bool, int)) and value in (0, 1):
            return bool(value)
        if isinstance(value, str) and value.lower() in ("true", "false", "1", "0"):
            return value.lower() in ("true", "1")
        raise ParameterError(f"parameter {name}={value!r}: must be true or false")
    if kind is str:
        if not isinstance(value, str):
            raise ParameterError(f"parameter {name}={value!r}: must be a string")
        return value
    if kind is int:
        names = meta.get("names") or {}
        if isinstance(value, str) and value.strip().lower() in names:
            value = names[value.strip().lower()]
        if isinstance(value, bool) or not (isinstance(value, int) or
                                           (isinstance(value, float) and value.is_integer())):
            try:
                value = int(str(value))
            except ValueError:
                words = "".join(f", {word}" for word in names)
                raise ParameterError(f"parameter {name}={value!r}: must be an integer"
                                     + (f" or one of{words[1:]}" if names else "")) from None
        value = int(value)
        if not FMI_INTEGER_MIN <= value <= FMI_INTEGER_MAX:
            # Python's int has no bound, but the value must pass through an
            # FMI Integer parameter and numpy's index arithmetic: without this
            # check numpy fails later with "Maximum allowed size exceeded"
            raise ParameterError(f"parameter {name}={value!r} is out of range: must fit an "
                                 f"FMI Integer (32-bit, [{FMI_INTEGER_MIN}, {FMI_INTEGER_MAX}])")
    else:
        if isinstance(value, bool):
            raise ParameterError(f"parameter {name}={value!r}: must be a number")
        try:
            value = float(value)
        except (TypeError, ValueError):
            raise ParameterError(f"parameter {name}={value!r}: must be a number") from None
        if not math.isfinite(value):
            raise ParameterError(f"parameter {name}={value!r}: must be finite "
                                 f"({describe_range(meta)}{unit})")
    low, high = meta["low"], meta["high"]
    bad = ((low is not None and (value < low or (meta["low_open"] and value == low))) or
           (high is not None and (value > high or (meta["high_open"] and value == high))))
    if bad:
        raise ParameterError(f"parameter {name}={value!r} is out of range: must be "
                             f"{describe_range(meta)}{unit}")
    return value


def validate(instance):
    """Check and coerce every field of a frozen parameter dataclass in place."""
    for f in dataclasses.fields(instance):
        if "kind" not in f.metadata:
            continue
        value = check_value(f.name, getattr(instance, f.name), f.metadata)
        object.__setattr__(instance, f.name, value)


def field_specs(cls):
    """{name: metadata} of a parameter dataclass, in declaration order."""
    return {f.name: f.metadata for f in dataclasses.fields(cls) if "kind" in f.metadata}


def build(cls, values):
    """Construct ``cls`` from a mapping, refusing names it does not know."""
    known = field_specs(cls)
    unknown = sorted(set(values) - set(known))
    if unknown:
        raise ParameterError(f"unknown parameter {unknown[0]!r} for {cls.__name__}")
    return cls(**values)
