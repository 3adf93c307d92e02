"""Designs as readable JSON files with units (`save_design`, `load_design`); never pickle.

A file holds every field of a `Design` as {"value": ..., "unit": ...}, the materials as nested
objects of the same kind, and the format's version:

    {"hexaflex_design": 2,
     "platform_radius": {"value": 40.0, "unit": "mm"},
     "alpha": {"value": 30.0, "unit": "deg"},
     "slider_angles": {"value": [150.0, ...], "unit": "deg"}, ...,
     "hinge_material": {"youngs_modulus": {"value": 128000.0, "unit": "MPa"},
                        "poisson_ratio": {"value": 0.3, "unit": "1"},
                        "yield_strength": {"value": 862.0, "unit": "MPa"}}, ...}

Units: lengths mm, angles deg (rad is read too), moduli and strengths MPa, ratios and element
counts "1". Angles are written in degrees chosen so that they convert back to exactly the same
radians (in rad where no such value exists), so that a saved design loads bit for bit. A yield
strength of null means none is given (inf in `Material`). Loading rejects unknown, missing and
mistyped fields and units. Version 1 files (before the PZT extension limits) load with the
default limits.
"""

import json
import math
import os
import pathlib

import numpy as np

from .design import N_LIMBS, Design, Material


VERSION = 2
_OPTIONAL_BEFORE = {1: ("extension_min", "extension_max")}
"""Fields that files of an older version lack; they load with `Design`'s defaults."""
_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
# field: (unit, shape); shape None for an int count
_FIELDS = {
    "platform_radius": ("mm", ()), "base_radius": ("mm", ()), "alpha": ("deg", ()),
    "platform_offsets": ("deg", (N_LIMBS,)), "slider_angles": ("deg", (N_LIMBS,)),
    "slider_tilts": ("deg", (N_LIMBS,)), "hinge_radius": ("mm", ()), "hinge_length": ("mm", ()),
    "strut_radius": ("mm", ()), "strut_length": ("mm", ()), "stroke_min": ("mm", ()),
    "stroke_max": ("mm", ()), "extension_min": ("mm", ()), "extension_max": ("mm", ()),
    "elements_per_hinge": ("1", None),
    "elements_per_strut": ("1", None),
}
_MATERIAL = {"youngs_modulus": "MPa", "poisson_ratio": "1", "yield_strength": "MPa"}
_MATERIALS = ("hinge_material", "strut_material")


def save_design(design: Design, path) -> pathlib.Path:
    """Writes `design` (concrete values) to `path` as JSON (see the module docstring), through a
    temporary file renamed into place; returns the path."""
    out = {"hexaflex_design": VERSION}
    for name, (unit, shape) in _FIELDS.items():
        value = getattr(design, name)
        if shape is None:
            out[name] = {"value": int(value), "unit": unit}
        elif unit == "deg":
            radians = np.asarray(value, np.float64)
            degrees = _to_degrees(radians)
            out[name] = ({"value": degrees, "unit": "deg"} if degrees is not None
                         else {"value": radians.tolist(), "unit": "rad"})
        else:
            out[name] = {"value": np.asarray(value, np.float64).tolist(), "unit": unit}
    for name in _MATERIALS:
        material = getattr(design, name)
        entry = {}
        for key, unit in _MATERIAL.items():
            value = float(getattr(material, key))
            entry[key] = {"value": None if value == math.inf else value, "unit": unit}
        out[name] = entry
    path = pathlib.Path(path)
    part = path.with_name(f".{path.name}.{os.getpid()}.part")
    part.write_text("{\n" + ",\n".join(f" {json.dumps(k)}: {json.dumps(v)}"
                                        for k, v in out.items()) + "\n}\n")   # a line a field
    os.replace(part, path)
    return path


def load_design(path) -> Design:
    """The `Design` in a JSON file written by `save_design` (or by hand in its format).

    Raises:
        ValueError: unknown, missing or mistyped fields, a unit other than the field's, a
            format version other than 2 or 1, non-finite numbers, or a design that fails `Design`
            validation.
    """
    text = pathlib.Path(path).read_text()
    try:
        data = json.loads(text, parse_constant=_read_constant)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not JSON ({error})") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: a design file holds a JSON object")
    version = data.get("hexaflex_design")
    if isinstance(version, bool) or version not in (VERSION, *_OPTIONAL_BEFORE):
        raise ValueError(f"{path}: format version {version!r} (hexaflex_design), expected "
                         f"{VERSION} (or an earlier {sorted(_OPTIONAL_BEFORE)})")
    absent = _OPTIONAL_BEFORE.get(version, ())
    _check_keys(path, "the design", data,
                {"hexaflex_design", *_FIELDS, *_MATERIALS} - set(absent))
    fields = {name: _read(path, name, data[name], unit, shape)
              for name, (unit, shape) in _FIELDS.items() if name not in absent}
    for name in _MATERIALS:
        entry = data[name]
        if not isinstance(entry, dict):
            raise ValueError(f"{path}: {name} must be an object of {sorted(_MATERIAL)}")
        _check_keys(path, name, entry, set(_MATERIAL))
        values = {key: _read(path, f"{name}.{key}", entry[key], unit, (),
                             allow_null=key == "yield_strength")
                  for key, unit in _MATERIAL.items()}
        try:
            fields[name] = Material(**values)
        except ValueError as error:   # Material's message names the key, not which material
            raise ValueError(f"{path}: {name}: {error}") from None
    return Design(**fields)


def _read_constant(name):
    # NaN, Infinity, -Infinity: read as floats here, rejected by `_read`, which names the field
    return float(name)


def _check_keys(path, what, data, expected):
    unknown, missing = sorted(set(data) - expected), sorted(expected - set(data))
    if unknown or missing:
        raise ValueError(f"{path}: {what} has unknown fields {unknown} and lacks {missing}")


def _read(path, name, entry, unit, shape, allow_null=False):
    if not (isinstance(entry, dict) and set(entry) == {"value", "unit"}):
        raise ValueError(f"{path}: {name} must be {{\"value\": ..., \"unit\": \"{unit}\"}}, "
                         f"got {entry!r}")
    value, given = entry["value"], entry["unit"]
    scale = 1.0
    if unit == "deg" and isinstance(given, str) and given in _ANGLE_UNITS:
        scale = _ANGLE_UNITS[given]
    elif given != unit:
        raise ValueError(f"{path}: {name} is in {unit!r}, got unit {given!r}")
    if shape is None:
        if not isinstance(value, int) or isinstance(value, bool):
            raise ValueError(f"{path}: {name} must be an integer, got {value!r}")
        return value
    if value is None and allow_null:
        return math.inf
    array = np.asarray(value, dtype=object)
    if array.shape != shape or not all(isinstance(v, int | float) and not isinstance(v, bool)
                                       for v in array.reshape(-1)):
        wanted = "a number" if shape == () else f"{shape[0]} numbers"
        raise ValueError(f"{path}: {name} must be {wanted}, got {value!r}")
    try:
        array = np.asarray(value, dtype=np.float64)
    except OverflowError:   # an integer beyond float64's range
        array = np.full(shape, np.inf)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{path}: {name} holds a non-finite number, got {value!r}")
    return float(array * scale) if shape == () else array * scale


def _to_degrees(radians):
    """Degrees that convert back (times pi / 180) to exactly `radians`, the shortest such
    decimals (50.0 for 50 deg), as Python floats; None where some angle has no such value (it is
    then written in rad)."""
    scale = _ANGLE_UNITS["deg"]
    out = []
    for r in np.atleast_1d(radians).tolist():
        d = r / scale
        # the shortest decimals first, then the floats up to 8 ulps either side of r / scale
        candidates = [round(d, digits) for digits in range(16)] + [d]
        up = down = d
        for _ in range(8):
            up, down = float(np.nextafter(up, np.inf)), float(np.nextafter(down, -np.inf))
            candidates += [up, down]
        exact = [c for c in candidates if c * scale == r]
        if not exact:
            return None
        out.append(exact[0])
    return out if np.ndim(radians) else out[0]
