"""Designs as JSON files: bit-for-bit round trips, units, and the rejection of malformed files."""

import dataclasses
import json

import jax
import numpy as np
import pytest

import mechanism as mech
from mechanism.reference import paper_tables


def _leaves_equal(a, b):
    la, ta = jax.tree_util.tree_flatten(a)
    lb, tb = jax.tree_util.tree_flatten(b)
    return ta == tb and all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
                            for x, y in zip(la, lb, strict=True))


def _odd_design():
    # Angles that are not round in degrees, a material without a yield strength or density, other
    # meshes.
    rng = np.random.default_rng(3)
    d = mech.paper_design("a", elements_per_hinge=3, elements_per_strut=2)
    return dataclasses.replace(
        d, alpha=0.4321, slider_angles=np.asarray(d.slider_angles) + rng.normal(0, 0.05, 6),
        slider_tilts=rng.normal(0, 0.1, 6), hinge_radius=0.2718281828,
        hinge_material=mech.Material(127000.0, 0.3))


@pytest.mark.parametrize("design", [mech.paper_design("a"), mech.paper_design("b"), _odd_design()],
                         ids=["a", "b", "odd"])
def test_round_trip_is_bit_for_bit(tmp_path, design):
    path = mech.save_design(design, tmp_path / "design.json")
    assert _leaves_equal(mech.load_design(path), design)


def test_file_is_readable_with_units(tmp_path):
    data = json.loads(mech.save_design(mech.paper_design("b"), tmp_path / "b.json").read_text())
    t1 = paper_tables()["table1"]   # the paper's Table I, in mm and degrees
    assert data["alpha"] == {"value": t1["alpha_deg"], "unit": "deg"}
    assert data["platform_radius"] == {"value": t1["r"], "unit": "mm"}
    assert data["platform_offsets"]["value"] == [10.0, -10.0, 10.0, -10.0, 10.0, -10.0]
    assert data["hinge_material"]["youngs_modulus"] == {"value": t1["E_hinge"], "unit": "MPa"}
    assert data["hinge_material"]["yield_strength"]["value"] == 862.0
    assert data["elements_per_hinge"] == {"value": 2, "unit": "1"}
    no_yield = json.loads(mech.save_design(_odd_design(), tmp_path / "o.json").read_text())
    assert no_yield["hinge_material"]["yield_strength"] == {"value": None, "unit": "MPa"}
    assert no_yield["hinge_material"]["density"] == {"value": None, "unit": "kg/m^3"}
    # the densities the paper's designs carry (mechanism.design cites them), in kg/m^3
    assert data["hinge_material"]["density"] == {"value": 8250.0, "unit": "kg/m^3"}
    assert data["strut_material"]["density"] == {"value": 2700.0, "unit": "kg/m^3"}
    assert data["platform_thickness"] == {"value": 10.0, "unit": "mm"}


def test_version_2_files_load_without_thickness_and_densities(tmp_path):
    data = json.loads(mech.save_design(mech.paper_design("b"), tmp_path / "b.json").read_text())
    data["hexaflex_design"] = 2
    for name in ("platform_thickness", *mech.design.ERROR_FIELDS):
        del data[name]
    for name in ("hinge_material", "strut_material"):
        del data[name]["density"]
    (tmp_path / "v2.json").write_text(json.dumps(data))
    old = mech.load_design(tmp_path / "v2.json")
    assert float(old.platform_thickness) == 10.0
    assert np.isnan(float(old.hinge_material.density))
    assert np.isnan(float(old.strut_material.density))


def test_version_3_files_load_as_drawings(tmp_path):
    # Files written before the as-built error fields (format 3): every error zero, a drawing.
    data = json.loads(mech.save_design(mech.paper_design("a"), tmp_path / "a.json").read_text())
    data["hexaflex_design"] = 3
    for name in mech.design.ERROR_FIELDS:
        del data[name]
    (tmp_path / "v3.json").write_text(json.dumps(data))
    old = mech.load_design(tmp_path / "v3.json")
    assert not old.as_built
    assert _leaves_equal(old, mech.paper_design("a"))


def test_angles_in_radians_are_read(tmp_path):
    design = mech.paper_design("b")
    data = json.loads(mech.save_design(design, tmp_path / "b.json").read_text())
    data["alpha"] = {"value": float(design.alpha), "unit": "rad"}
    (tmp_path / "rad.json").write_text(json.dumps(data))
    assert float(mech.load_design(tmp_path / "rad.json").alpha) == float(design.alpha)


def _edited(tmp_path, edit):
    data = json.loads(mech.save_design(mech.paper_design("b"), tmp_path / "b.json").read_text())
    edit(data)
    path = tmp_path / "edited.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.update(colour={"value": 1, "unit": "1"}), "unknown fields \\['colour'\\]"),
    (lambda d: d.pop("hinge_length"), "lacks \\['hinge_length'\\]"),
    (lambda d: d["hinge_material"].pop("poisson_ratio"), "lacks \\['poisson_ratio'\\]"),
    (lambda d: d["strut_material"].update(colour={"value": 2.7, "unit": "1"}),
     "unknown fields \\['colour'\\]"),
    (lambda d: d["strut_material"].update(density={"value": 2.7, "unit": "g/cm3"}),
     "in 'kg/m\\^3', got unit 'g/cm3'"),
    (lambda d: d.update(hinge_length={"value": 5.0, "unit": "m"}), "in 'mm', got unit 'm'"),
    (lambda d: d.update(hinge_length=5.0), "must be \\{\"value\""),
    (lambda d: d.update(slider_tilts={"value": [0.0] * 5, "unit": "deg"}), "6 numbers"),
    (lambda d: d.update(hinge_radius={"value": True, "unit": "mm"}), "a number"),
    (lambda d: d.update(elements_per_hinge={"value": 2.0, "unit": "1"}), "an integer"),
    (lambda d: d.update(hexaflex_design=6), "format version 6"),
    (lambda d: d.update(hinge_radius={"value": 9.0, "unit": "mm"}), "thinner than its strut"),
])
def test_malformed_files_are_rejected(tmp_path, edit, message):
    with pytest.raises(ValueError, match=message):
        mech.load_design(_edited(tmp_path, edit))


def test_non_finite_numbers_are_rejected(tmp_path):
    text = mech.save_design(mech.paper_design("b"), tmp_path / "b.json").read_text()
    (tmp_path / "nan.json").write_text(text.replace('"value": 20.0', '"value": NaN', 1))
    with pytest.raises(ValueError, match="non-finite"):
        mech.load_design(tmp_path / "nan.json")


def test_version_1_files_load_with_the_default_pzt_stroke(tmp_path):
    # Files written before the PZT extension limits (format 1) hold every other field.
    path = mech.save_design(dataclasses.replace(mech.paper_design("b"), extension_min=-0.01,
                                                extension_max=0.02), tmp_path / "v2.json")
    data = json.loads(path.read_text())
    assert data["extension_max"] == {"value": 0.02, "unit": "mm"}
    for name in ("extension_min", "extension_max", "platform_thickness",
                 *mech.design.ERROR_FIELDS):
        del data[name]
    for name in ("hinge_material", "strut_material"):
        del data[name]["density"]
    data["hexaflex_design"] = 1
    (tmp_path / "v1.json").write_text(json.dumps(data))
    old = mech.load_design(tmp_path / "v1.json")
    assert float(old.extension_max) == 0.5 * mech.design.PZT_STROKE == -float(old.extension_min)
    new = mech.load_design(path)
    assert _leaves_equal(dataclasses.replace(old, extension_min=-0.01, extension_max=0.02,
                                             hinge_material=new.hinge_material,
                                             strut_material=new.strut_material), new)
