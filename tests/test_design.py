import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import documented_parameters

import mechanism as mech
from mechanism import geometry


def test_paper_designs_match_table1():
    # Source: the paper's Table I, and mechanism/geometry.py for the values it leaves implicit.
    for layout in "ab":
        d = mech.paper_design(layout)
        assert float(d.platform_radius) == 20 and float(d.base_radius) == 90
        assert np.isclose(float(d.alpha), np.deg2rad(50))
        assert float(d.hinge_radius) == 0.9 and float(d.hinge_length) == 12
        assert float(d.strut_radius) == 4 and float(d.strut_length) == 76
        assert float(d.hinge_material.youngs_modulus) == 130_000
        assert float(d.strut_material.youngs_modulus) == 70_000
        assert float(d.limb_length) == 100
        assert (float(d.stroke_min), float(d.stroke_max)) == (-5, 5)


def test_home_height_is_the_papers():
    # Source: the paper, Section IV-B: "initial position height is z = 71.03 mm".
    for layout in "ab":
        assert abs(float(geometry.home_height(mech.paper_design(layout))) - 71.03) < 5e-3


def test_slider_directions_as_printed_in_the_paper():
    # Source: the paper's a1..a6 (structure (a)) and b_i = B_i/|B_i| (structure (b)), Section IV.
    r3 = np.sqrt(3) / 2
    expected_a = [[0.5, r3, 0], [-0.5, -r3, 0], [-1, 0, 0], [1, 0, 0], [0.5, -r3, 0], [-0.5, r3, 0]]
    np.testing.assert_allclose(geometry.slider_directions(mech.paper_design("a")), expected_a,
                               atol=1e-15)
    d = mech.paper_design("b")
    base = np.asarray(geometry.base_points(d))
    np.testing.assert_allclose(geometry.slider_directions(d),
                               base / np.linalg.norm(base, axis=1, keepdims=True), atol=1e-15)
    # Structure (a): B1, B2 on one rail (the rail is along a1), likewise B3, B4 and B5, B6.
    da = mech.paper_design("a")
    base, dirs = np.asarray(geometry.base_points(da)), np.asarray(geometry.slider_directions(da))
    for i in (0, 2, 4):
        chord = base[i + 1] - base[i]
        assert abs(np.cross(chord, dirs[i])[2]) < 1e-12 * np.linalg.norm(chord)


@pytest.mark.parametrize("field, value, match", [
    ("hinge_radius", -0.9, "hinge_radius must be positive"),
    ("platform_radius", 0.0, "platform_radius must be positive"),
    ("strut_length", float("nan"), "strut_length must be finite"),
    ("hinge_radius", 5.0, "hinge_radius .* must be smaller than strut_radius"),
    ("strut_length", 40.0, "limb length .* not longer than the horizontal"),
    ("alpha", np.deg2rad(130), "alpha must lie in"),
    ("stroke_min", 6.0, "stroke_min .* must be below"),
    ("slider_angles", np.zeros(5), r"slider_angles must have shape \(6,\)"),
    ("slider_tilts", np.full(6, np.pi / 2), "slider_tilts must lie in"),
    ("elements_per_hinge", 0, "elements_per_hinge must be a positive int"),
])
def test_malformed_design_raises_naming_the_field(field, value, match):
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(mech.paper_design("a"), **{field: value})


def test_bad_material_raises():
    with pytest.raises(ValueError, match="youngs_modulus must be positive"):
        mech.Material(-1.0, 0.3)
    with pytest.raises(ValueError, match="poisson_ratio"):
        mech.Material(1000.0, 0.6)
    assert np.isclose(float(mech.Material(260.0, 0.3).shear_modulus), 100.0)


def test_bad_layout_raises():
    with pytest.raises(ValueError, match="layout must be 'a' or 'b'"):
        mech.paper_design("c")


def test_design_is_a_pytree_of_float_leaves_with_static_mesh():
    d = mech.paper_design("a", elements_per_hinge=4)
    leaves, treedef = jax.tree_util.tree_flatten(d)
    assert all(jnp.asarray(x).dtype == jnp.float64 for x in leaves)
    # One leaf per float attribute that the docstrings of Design and Material list, of the
    # size they document ("(6,)" per limb), none for the static mesh sizes.
    paths = jax.tree_util.tree_flatten_with_path(d)[0]
    found = {jax.tree_util.keystr(p)[1:]: int(np.size(x)) for p, x in paths}
    assert found == documented_parameters()
    rebuilt = jax.tree_util.tree_unflatten(treedef, leaves)
    assert rebuilt.elements_per_hinge == 4
    # A different mesh is a different static structure (a new compile), not a leaf.
    assert treedef != jax.tree_util.tree_structure(mech.paper_design("a", elements_per_hinge=8))
    with pytest.raises(dataclasses.FrozenInstanceError):
        d.hinge_radius = 1.0


def test_gradients_and_tracers_travel_in_a_design_without_validation():
    d = mech.paper_design("a")
    # A cotangent Design holds negative "radii" and zero "lengths": it must not be validated.
    grad = jax.grad(lambda d: -geometry.home_height(d) - 0.0 * d.hinge_radius)(d)
    assert isinstance(grad, mech.Design)
    assert float(grad.base_radius) != 0.0
    assert float(jax.jit(geometry.home_height)(d)) == pytest.approx(71.0303, abs=1e-4)


def test_vmap_over_stacked_designs():
    designs = [dataclasses.replace(mech.paper_design("b"), platform_radius=r) for r in (18., 20., 22.)]
    heights = jax.vmap(geometry.home_height)(mech.stack_designs(designs))
    for h, d in zip(np.asarray(heights), designs, strict=True):
        assert h == pytest.approx(float(geometry.home_height(d)), rel=1e-14)
