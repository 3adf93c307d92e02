"""optimize.parametrization: round trips, bounds, symmetry, and designs outside the valid set."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import geometry
from mechanism.core.units import DEG
from optimize.parametrization import BOUNDS, Parametrization


def _rot120(points):
    c, s = np.cos(120 * DEG), np.sin(120 * DEG)
    return points @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]])


@pytest.mark.parametrize("layout", ["a", "b"])
def test_paper_designs_round_trip(layout):
    design = mech.paper_design(layout)
    p = Parametrization(design)
    back = p.to_design(p.from_design(design))
    for name in ("platform_radius", "base_radius", "alpha", "platform_offsets", "slider_tilts",
                 "hinge_radius", "hinge_length", "strut_length", "stroke_max"):
        np.testing.assert_allclose(getattr(back, name), getattr(design, name), rtol=0,
                                   atol=1e-12)
    np.testing.assert_allclose(geometry.slider_directions(back),
                               geometry.slider_directions(design), rtol=0, atol=1e-12)


def test_paper_layouts_are_psi_zero_and_plus_minus_55_deg():
    # mechanism/geometry.py: (b) radial sliders; (a) rails at 60, 240, ... deg, 55 deg off the radial
    # direction of attachment points at 25 and 95 deg (alpha = 50 deg).
    for layout, psi in (("b", [0.0, 0.0]), ("a", [-55.0, 55.0])):
        p = Parametrization(mech.paper_design(layout))
        values = p.values(p.from_design(mech.paper_design(layout)))
        np.testing.assert_allclose(np.asarray(values["slider_angles"]) / DEG, psi, atol=1e-9)


@pytest.mark.parametrize("symmetry, size", [("three_fold", 11), ("per_limb", 23)])
def test_vector_round_trip_and_bounds(symmetry, size):
    p = Parametrization(mech.paper_design("b"), symmetry=symmetry)
    assert p.size == size == len(p.labels)
    rng = np.random.default_rng(0)
    u = rng.normal(0.0, 2.0, p.size)
    np.testing.assert_allclose(p.from_design(p.to_design(u)), u, rtol=0, atol=1e-8)
    for big in (rng.normal(0.0, 30.0, p.size), np.full(p.size, 40.0), np.full(p.size, -40.0)):
        for name, q in p.values(big).items():
            q = np.asarray(q)
            assert np.all(q >= BOUNDS[name].low) and np.all(q <= BOUNDS[name].high), name


def test_three_fold_designs_are_invariant_under_a_120_deg_turn():
    p = Parametrization(mech.paper_design("a"))
    design = p.to_design(np.random.default_rng(1).normal(0.0, 1.0, p.size))
    for points in (geometry.base_points(design), geometry.platform_points(design),
                   geometry.slider_directions(design)):
        # limb i turned by 120 deg about z is limb i + 2
        np.testing.assert_allclose(_rot120(np.asarray(points)), np.roll(points, -2, axis=0),
                                   rtol=0, atol=1e-12)


def test_per_limb_frees_every_limb():
    p = Parametrization(mech.paper_design("b"), free=("slider_tilts",), symmetry="per_limb")
    u = np.linspace(-1.0, 1.0, 6)
    tilts = np.asarray(p.to_design(u).slider_tilts)
    assert len(set(np.round(tilts, 12))) == 6
    b = BOUNDS["slider_tilts"]
    np.testing.assert_allclose(tilts, b.low + (b.high - b.low) / (1 + np.exp(-u)), atol=1e-15)


def test_map_is_differentiable_with_the_sigmoid_derivative():
    p = Parametrization(mech.paper_design("b"))
    u = np.random.default_rng(2).normal(0.0, 1.0, p.size)
    i = p.labels.index("hinge_radius")
    g = jax.grad(lambda u: p.to_design(u).hinge_radius)(jnp.asarray(u))
    s = 1 / (1 + np.exp(-u[i]))
    b = BOUNDS["hinge_radius"]
    assert g[i] == pytest.approx((b.high - b.low) * s * (1 - s), rel=1e-12)
    assert np.count_nonzero(np.asarray(g)) == 1


def test_designs_outside_the_valid_set_are_built_and_their_margins_say_so():
    # Widest base, smallest platform, shortest hinges: limbs of 84 mm cannot bridge the gap.
    p = Parametrization(mech.paper_design("b"))
    u = np.zeros(p.size)
    for name, value in (("base_radius", 40.0), ("platform_radius", -40.0),
                        ("hinge_length", -40.0)):
        u[p.labels.index(name)] = value
    margins = mech.design_margins(p.to_design(u))
    assert float(margins["reach"]) < 0
    with pytest.raises(ValueError, match="no home pose"):
        dataclasses.replace(p.to_design(u))   # Design validation refuses it


def test_from_design_rejects_what_the_map_cannot_reach():
    base = mech.paper_design("b")
    p = Parametrization(base)
    asymmetric = mech.paper_design("b")
    offsets = np.asarray(asymmetric.platform_offsets).copy()
    offsets[2] += 0.01
    with pytest.raises(ValueError, match="not three-fold symmetric"):
        p.from_design(dataclasses.replace(asymmetric, platform_offsets=offsets))
    with pytest.raises(ValueError, match="strut_length is fixed"):
        p.from_design(dataclasses.replace(base, strut_length=80.0))
    with pytest.raises(ValueError, match="outside its bounds"):
        p.from_design(dataclasses.replace(base, hinge_radius=2.5, strut_radius=4.0))
    with pytest.raises(ValueError, match="without bounds"):
        Parametrization(base, free=("strut_radius",))
    with pytest.raises(ValueError, match="symmetry"):
        Parametrization(base, symmetry="mirror")
