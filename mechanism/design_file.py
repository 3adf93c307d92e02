"""Designs as readable JSON files with units (`save_design`, `load_design`); never pickle.

A file holds every field of a `Design` as {"value": ..., "unit": ...}, the materials as nested
objects of the same kind, and the format's version:

    {"hexaflex_design": 2,
     "platform_radius": {"value": 40.0, "unit": "mm"},
     "alpha": {"value": 30.0, "unit": "deg"},
     "slider_angles": {"value": [150.0, ...], "unit": "deg"}, ...,
     "hinge_material": {"youngs_modulus": {"value": 128000.0, "unit": "MPa"},
                        "poisson_ratio": {"value": 0.3, "unit": "1"},
                        "yield_strength": {"value": 862.0, "unit": "MPa"},
                        "density": {"value": 8250.0, "unit": "kg/m^3"}}, ...}

Units: lengths mm, angles deg (rad is read too), moduli and strengths MPa, densities kg/m^3
(t/mm^3 inside, `units.KG_PER_M3`; t/mm^3 is read too), ratios and element counts "1". Angles and
densities are written in deg and kg/m^3 chosen so that they convert back to exactly the same rad
and t/mm^3 (in rad, t/mm^3 where no such number exists), so that a saved design loads bit for
bit. A yield strength or density of null means none is given (inf, NaN in `Material`). Loading
rejects unknown, missing and mistyped fields and units. Files of an earlier version load with the
defaults of what they lack: version 1 (before the PZT extension limits), 2 (before the
platform thickness and the densities: 10 mm, none given), 3 (before the as-built error fields:
zero) and 4 (before the hinges' radius and the struts' stiffness errors: zero). A design's
`as_built` flag is not written: it loads True where some error is nonzero.
"""

import json
import math
import os
import pathlib

import numpy as np

from .core.units import KG_PER_M3
from .design import N_LIMBS, Design, Material


VERSION = 5
_ERRORS = ("base_point_errors", "platform_point_errors", "limb_length_errors", "slider_offsets")
_COMPLIANCE_ERRORS = ("hinge_radius_errors", "strut_stiffness_errors")
_OPTIONAL_BEFORE = {1: ("extension_min", "extension_max", "platform_thickness", "density",
                        *_ERRORS, *_COMPLIANCE_ERRORS),
                    2: ("platform_thickness", "density", *_ERRORS, *_COMPLIANCE_ERRORS),
                    3: (*_ERRORS, *_COMPLIANCE_ERRORS), 4: _COMPLIANCE_ERRORS}
"""Fields (and the materials' "density") that files of an older version lack; they load with
`Design`'s and `Material`'s defaults."""
_ANGLE_UNITS = {"deg": math.pi / 180.0, "rad": 1.0}
_DENSITY_UNITS = {"kg/m^3": KG_PER_M3, "t/mm^3": 1.0}
FIELDS = {
    "platform_radius": ("mm", ()), "base_radius": ("mm", ()), "alpha": ("deg", ()),
    "platform_offsets": ("deg", (N_LIMBS,)), "slider_angles": ("deg", (N_LIMBS,)),
    "slider_tilts": ("deg", (N_LIMBS,)), "hinge_radius": ("mm", ()), "hinge_length": ("mm", ()),
    "strut_radius": ("mm", ()), "strut_length": ("mm", ()), "stroke_min": ("mm", ()),
    "stroke_max": ("mm", ()), "extension_min": ("mm", ()), "extension_max": ("mm", ()),
    "platform_thickness": ("mm", ()), "base_point_errors": ("mm", (N_LIMBS, 3)),
    "platform_point_errors": ("mm", (N_LIMBS, 3)), "limb_length_errors": ("mm", (N_LIMBS,)),
    "slider_offsets": ("mm", (N_LIMBS,)), "hinge_radius_errors": ("mm", (N_LIMBS, 2)),
    "strut_stiffness_errors": ("1", (N_LIMBS,)), "elements_per_hinge": ("1", None),
    "elements_per_strut": ("1", None),
}
"""A design file's fields: (unit, shape); shape None for an int count."""
MATERIAL_KEYS = {"youngs_modulus": "MPa", "poisson_ratio": "1", "yield_strength": "MPa",
                 "density": "kg/m^3"}
"""A material's keys in a design file and their units."""
_NOT_GIVEN = {"yield_strength": math.inf, "density": math.nan}
"""What null reads as, per material key."""
MATERIALS = ("hinge_material", "strut_material")
"""A design file's materials (objects of `MATERIAL_KEYS`)."""


def save_design(design: Design, path) -> pathlib.Path:
    """Writes `design` (concrete values) to `path` as JSON (see the module docstring), through a
    temporary file renamed into place; returns the path."""
    out = {"hexaflex_design": VERSION}
    for name, (unit, shape) in FIELDS.items():
        value = getattr(design, name)
        if shape is None:
            out[name] = {"value": int(value), "unit": unit}
        elif unit == "deg":
            radians = np.asarray(value, np.float64)
            degrees = _exact_in(radians, _ANGLE_UNITS["deg"])
            out[name] = ({"value": degrees, "unit": "deg"} if degrees is not None
                         else {"value": radians.tolist(), "unit": "rad"})
        else:
            out[name] = {"value": np.asarray(value, np.float64).tolist(), "unit": unit}
    for name in MATERIALS:
        material = getattr(design, name)
        entry = {}
        for key, unit in MATERIAL_KEYS.items():
            value = float(getattr(material, key))
            if not math.isfinite(value):
                entry[key] = {"value": None, "unit": unit}
            elif key == "density":
                per_m3 = _exact_in(value, _DENSITY_UNITS["kg/m^3"])
                entry[key] = ({"value": per_m3, "unit": "kg/m^3"} if per_m3 is not None
                              else {"value": value, "unit": "t/mm^3"})
            else:
                entry[key] = {"value": value, "unit": unit}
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
            format version other than 5, 4, 3, 2 or 1, non-finite numbers, or a design that
            fails `Design` validation.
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
                {"hexaflex_design", *FIELDS, *MATERIALS} - set(absent))
    fields = {name: _read(path, name, data[name], unit, shape)
              for name, (unit, shape) in FIELDS.items() if name not in absent}
    for name in MATERIALS:
        entry = data[name]
        if not isinstance(entry, dict):
            raise ValueError(f"{path}: {name} must be an object of {sorted(MATERIAL_KEYS)}")
        keys = set(MATERIAL_KEYS) - set(absent)
        _check_keys(path, name, entry, keys)
        values = {key: _read(path, f"{name}.{key}", entry[key], unit, (),
                             null=_NOT_GIVEN.get(key))
                  for key, unit in MATERIAL_KEYS.items() if key in keys}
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


def _read(path, name, entry, unit, shape, null=None):
    if not (isinstance(entry, dict) and set(entry) == {"value", "unit"}):
        raise ValueError(f"{path}: {name} must be {{\"value\": ..., \"unit\": \"{unit}\"}}, "
                         f"got {entry!r}")
    value, given = entry["value"], entry["unit"]
    scale = 1.0
    if unit == "deg" and isinstance(given, str) and given in _ANGLE_UNITS:
        scale = _ANGLE_UNITS[given]
    elif unit == "kg/m^3" and isinstance(given, str) and given in _DENSITY_UNITS:
        scale = _DENSITY_UNITS[given]
    elif given != unit:
        raise ValueError(f"{path}: {name} is in {unit!r}, got unit {given!r}")
    if shape is None:
        if not isinstance(value, int) or isinstance(value, bool):
            raise ValueError(f"{path}: {name} must be an integer, got {value!r}")
        return value
    if value is None and null is not None:
        return null
    array = np.asarray(value, dtype=object)
    if array.shape != shape or not all(isinstance(v, int | float) and not isinstance(v, bool)
                                       for v in array.reshape(-1)):
        wanted = ("a number" if shape == () else f"{shape[0]} numbers" if len(shape) == 1
                  else f"{shape[0]} lists of {shape[1]} numbers")
        raise ValueError(f"{path}: {name} must be {wanted}, got {value!r}")
    try:
        array = np.asarray(value, dtype=np.float64)
    except OverflowError:   # an integer beyond float64's range
        array = np.full(shape, np.inf)
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{path}: {name} holds a non-finite number, got {value!r}")
    return float(array * scale) if shape == () else array * scale


def _exact_in(value, scale):
    """Numbers in a unit that convert back (times `scale`: pi / 180 for degrees) to exactly
    `value`, the shortest such decimals (50.0 for 50 deg), as Python floats; None where some
    entry has no such number (it is then written in the internal unit: rad, t/mm^3)."""
    out = []
    for r in np.atleast_1d(value).tolist():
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
    return out if np.ndim(value) else out[0]
