"""Clearances (`mechanism.analysis.clearance`) against python-fcl, an independent collision library
(its analytic capsule distances, GJK for the capsule against the platform's cylinder and for boxes):
the exact clearances agree with fcl's, and the smooth ones never report clearance where fcl
finds contact, over dense poses of (a), (b), the committed optimised design, the buildable
study's chosen design and crowded variants that do collide."""

import dataclasses
import functools
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import need_package

import mechanism as mech
from mechanism import clearance as cl, collision, gradcheck
from optimize.study import committed_study


def _crowded_limbs():
    """(b) with its platform points pushed together in pairs (10 deg apart: 3.5 mm) and 2 mm
    hinges: neighbouring platform hinges overlap at the platform."""
    b = mech.paper_design("b")
    offsets = np.tile([30.0, -30.0], 3) * mech.units.DEG
    return dataclasses.replace(b, platform_offsets=offsets, hinge_radius=2.0)


def _crowded_carriages():
    """(a) with alpha = 20 deg: the two carriages of each short side 31 mm apart, centre to
    centre, and 25 mm wide, on rails 60 deg apart: their footprints overlap."""
    return dataclasses.replace(mech.paper_design("a"), alpha=20.0 * mech.units.DEG)


DESIGNS = {"a": lambda: mech.paper_design("a"), "b": lambda: mech.paper_design("b"),
           "optimised": lambda: committed_study().design,
           "buildable": lambda: committed_study(buildable=True).design,
           "crowded_limbs": _crowded_limbs}


@functools.lru_cache(maxsize=None)
def _states(name, n=120):
    """The design, its poses (home and n random ones within +-3 mm, +-3 deg) and the inverse
    equilibria there under the paper's load."""
    design = DESIGNS[name]()
    poses = np.concatenate([np.zeros((1, 6)), mech.workspace.random_poses(
        design, n, 7, 3.0, 3.0 * mech.units.DEG)])
    eq = mech.solve_inverse(design, poses, mech.reference.paper_load())
    assert bool(np.all(eq.converged)), name
    return design, poses, eq


_CLEARANCES = jax.jit(cl.equilibrium_clearances)
_PAIRS = jax.jit(jax.vmap(cl.pair_clearances, in_axes=(None, 0, 0, 0)))


def test_segment_distance_matches_fcl_capsules():
    """Random capsule pairs, separated or overlapping: the surface distance equals fcl's analytic
    capsule distance to 1e-9 mm where they are apart, and is negative exactly where fcl finds
    contact."""
    need_package("fcl")
    rng = np.random.default_rng(3)
    p = rng.uniform(-10, 10, (400, 4, 3))
    p[:50, 3] = p[:50, 2] + 0.3 * (p[:50, 1] - p[:50, 0])     # some nearly parallel
    radii = rng.uniform(0.2, 3.0, (400, 2))
    ours = np.asarray(cl.segment_distance(*(jnp.asarray(p[:, k]) for k in range(4)))) \
        - radii.sum(1)
    theirs = np.array([collision.distance(collision.capsule(q[0], q[1], r[0]),
                                         collision.capsule(q[2], q[3], r[1])) for q, r in zip(p, radii)])
    apart = np.isfinite(theirs)
    assert 50 < apart.sum() < 390
    np.testing.assert_allclose(ours[apart], theirs[apart], rtol=0, atol=1e-9)
    assert np.all(ours[~apart] <= 0.0)


def test_segment_disc_distance_matches_dense_sampling():
    """Capsules against the platform disc (radius 20, 10 mm thick), our golden-section minimum
    against the least of 200 001 sampled points' distances (numpy, by the cylinder's
    closed-form distance): never above it, and below by no more than half the samples' spacing
    (the distance is 1-Lipschitz along the segment), 8e-5 mm."""
    rng = np.random.default_rng(6)
    p0 = np.array([22.0, 0.0, -3.0]) + rng.normal(size=(40, 3)) * [4, 4, 4]
    p1 = p0 + np.array([20.0, 3.0, -30.0]) + rng.normal(size=(40, 3)) * 10
    ours = np.asarray(cl.segment_disc_distance(jnp.asarray(p0), jnp.asarray(p1), 20.0, 5.0))
    s = np.linspace(0.0, 1.0, 200_001)[:, None]
    for k in range(40):
        x = p0[k] + s * (p1[k] - p0[k])
        q = np.stack([np.hypot(x[:, 0], x[:, 1]) - 20.0, np.abs(x[:, 2]) - 5.0], axis=1)
        sampled = np.min(np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(1), 0))
        half_spacing = 0.5 * np.linalg.norm(p1[k] - p0[k]) / 200_000    # the distance is 1-Lipschitz
        assert -1e-8 < sampled - ours[k] < 1e-8 + half_spacing


def test_segment_distance_derivative_matches_finite_differences():
    rng = np.random.default_rng(4)
    p = jnp.asarray(rng.uniform(-10, 10, (4, 3)))
    dp = jnp.asarray(rng.normal(size=(4, 3)))
    f = lambda x: cl.segment_distance(x[0], x[1], x[2], x[3])
    h = 1e-6
    fd = (f(p + h * dp) - f(p - h * dp)) / (2 * h)
    assert abs(float(jax.jvp(f, (p,), (dp,))[1]) - float(fd)) < 1e-7


@pytest.mark.parametrize("name", list(DESIGNS))
def test_limb_clearances_agree_with_fcl_over_poses(name):
    """At home and 120 random poses (+-3 mm, +-3 deg, the loaded inverse equilibria): the least
    limb-to-limb surface distance equals fcl's least capsule distance to 1e-9 mm, the least
    distance of the limbs (but the platform hinges) from the platform disc equals fcl's
    capsule-cylinder distance to its GJK tolerance, and the smooth minima lie below fcl's
    everywhere: never clearance where fcl finds contact (which it does for the crowded
    design)."""
    need_package("fcl")
    design, poses, eq = _states(name)
    nodes = np.asarray(cl.limb_nodes(design, eq))
    radii = np.asarray(cl.element_radii(design))
    c = _CLEARANCES(design, eq)
    pairs = _PAIRS(design, jnp.asarray(nodes), eq.centre, eq.rotation)
    limb_fcl, platform_fcl = (np.array(x) for x in zip(*(
        collision.limb_distances(design, nodes[k], eq.centre[k], eq.rotation[k], radii)
        for k in range(len(poses)))))
    apart = np.isfinite(limb_fcl)
    np.testing.assert_allclose(np.asarray(pairs["limb_limb"])[apart], limb_fcl[apart], atol=1e-9)
    assert np.all(np.asarray(pairs["limb_limb"])[~apart] <= 0.0)
    # fcl's capsule-cylinder GJK lands above the exact distance (0.14 mm once, for (b), where
    # dense sampling agrees with ours to 1e-14: `test_segment_disc_distance_matches_dense_
    # sampling`); most of its answers within 1e-5 mm of ours
    platform = np.asarray(pairs["limb_platform"])
    assert collision.never_above(platform, platform_fcl)
    assert np.quantile(platform_fcl - platform, 0.9) < 1e-5
    smooth = cl.smooth_min(pairs["limb_limb"], axis=-1)
    assert collision.never_above(smooth, limb_fcl.min(axis=1))
    assert collision.never_above(c.limb_limb, limb_fcl.min(axis=1))
    if name == "crowded_limbs":
        touching = (limb_fcl.min(axis=1) < cl.LIMB_GAP_MM)
        assert touching.all() and (~apart).any()        # fcl: contact, and closer than the gap
        assert np.all(np.asarray(smooth) < cl.LIMB_GAP_MM)
    else:
        assert np.all(limb_fcl.min(axis=1) > cl.LIMB_GAP_MM)


@pytest.mark.parametrize("name", ["a", "b", "optimised", "buildable", "crowded_carriages"])
def test_carriage_gaps_lower_bound_fcl_boxes(name):
    """The carriages' separating-axis gaps against fcl's distances between the swept boxes and
    between the carriages themselves at 60 random input pairs along the travel: never above
    them, and negative wherever fcl finds contact (the crowded variant, which it does)."""
    need_package("fcl")
    design = mech.paper_design("a") if name == "a" else (
        _crowded_carriages() if name == "crowded_carriages" else DESIGNS[name]())
    car = cl.Carriage()
    gaps = np.asarray(cl.carriage_gaps(design, car))
    lo, hi = float(design.stroke_min), float(design.stroke_max)
    swept_fcl = collision.swept_carriage_distances(design, car)
    apart = np.isfinite(swept_fcl)
    assert np.all(gaps[apart] <= swept_fcl[apart] + 1e-9) and np.all(gaps[~apart] < 0)
    rng = np.random.default_rng(5)
    contact = np.zeros(len(cl.LIMB_PAIRS), bool)
    for k, (i, j) in enumerate(cl.LIMB_PAIRS):
        for qi, qj in rng.uniform(lo, hi, (60, 2)):
            d = collision.distance(collision.carriage_box(design, i, qi, car.length, car),
                                   collision.carriage_box(design, j, qj, car.length, car))
            assert gaps[k] <= d + 1e-9 if np.isfinite(d) else gaps[k] < 0
            contact[k] |= d == -np.inf
    assert np.all(gaps[contact] < 0)
    assert contact.any() == (name == "crowded_carriages")


def test_platform_and_base_clearances_by_hand():
    """(b) at home, by hand: the platform hinge's far end lies l_f (z0 / L) below the mid-plane
    and l_f |B - M|_xy / L outside the rim; the base hinge's far end l_f z0 / L above the base:
    platform_below = 12 * 71.0303 / 100 - 5, platform_outside = 12 * sqrt(100^2 - 71.0303^2) /
    100 (the limbs lie in radial planes through the rim points only where the offsets are zero,
    so the offsets' share is taken from the geometry), limb_base = 12 * 0.710303 - 4 mm."""
    b = mech.paper_design("b")
    home = cl.check_clearances(b)
    z0 = float(mech.geometry.home_height(b))
    assert abs(home.platform_below - (12.0 * z0 / 100.0 - 5.0)) < 1e-9
    assert abs(home.limb_base - (12.0 * z0 / 100.0 - 4.0)) < 1e-9
    m = np.asarray(mech.geometry.platform_points(b))[0]
    gap = np.asarray(mech.geometry.base_points(b))[0] - m
    outward = m[:2] / np.linalg.norm(m[:2])
    assert abs(home.platform_outside - 12.0 / 100.0 * gap[:2] @ outward) < 1e-9


def test_colliding_design_is_refused_by_name():
    with pytest.raises(ValueError, match="limb_limb"):
        cl.check_clearances(_crowded_limbs())
    with pytest.raises(ValueError, match="carriage"):
        cl.check_clearances(_crowded_carriages())


def _rigid_smooth(design, poses):
    nodes = jax.vmap(cl.rigid_limb_nodes, in_axes=(None, 0))(design, poses)
    centres, rotations = jax.vmap(cl.pose_frame, in_axes=(None, 0))(design, poses)
    return jnp.stack(cl.smooth_clearances(design, nodes, centres, rotations))


@pytest.mark.parametrize("name", ["b", "optimised"])
def test_smooth_clearances_derivatives_match_finite_differences(name):
    """The smooth clearances of the straight limbs at 8 poses, every design field against
    central differences (`mechanism.core.gradcheck`): (b) is mirror-symmetric, where exact minima
    and maxima of tied pairs have no derivative (the smooth ones do)."""
    design = DESIGNS[name]()
    poses = jnp.asarray(mech.workspace.random_poses(design, 8, 11, 2.0, 2.0 * mech.units.DEG))
    report = gradcheck.check_gradients(_rigid_smooth, design, args=(poses,))
    wrong = {k: r for k, r in report.items() if r.error > 1e-6 and abs(r.ad - r.fd) > 1e-9}
    assert not wrong, wrong     # (zero derivatives: ad 1e-29 against fd 9e-12 of round-off)


_ESTIMATOR_GRADIENT = """
import json, jax, jax.numpy as jnp, numpy as np
import mechanism as mech
from optimize import objectives
from optimize.parametrization import Parametrization
p = Parametrization(mech.paper_design("b"))
f = jax.jit(lambda u: objectives.measures(p.to_design(u), objectives.Estimator(clearances=True))
            .clearance)
u = jnp.asarray(p.from_design(mech.paper_design("b")))
jac = np.asarray(jax.jacfwd(f)(u))
h = 1e-5
fd = np.stack([(f(u + h * e) - f(u - h * e)) / (2 * h) for e in np.eye(len(u))], axis=1)
print(json.dumps({"jac": jac.tolist(), "fd": fd.tolist()}))
"""


@pytest.mark.heavy
def test_clearance_constraint_gradient_through_the_estimator():
    """`Measures.clearance` at the loop estimator (the checking poses' compliant equilibria,
    implicit derivatives), its Jacobian in the optimiser's u against central differences, at (b)
    (measured: 2.7e-7 worst against entries up to 15).

    Run in a fresh Python with the user's flags (XLA_FLAGS empty: the toolkit adds its own, as
    for a user). The suite once ran at XLA's optimisation level 0 without fusion emitters: under
    those two together XLA:CPU (jaxlib 0.10.2) compiled this program's limb-platform row to NaN
    (either alone was fine), while the same primitives run one by one gave finite numbers."""
    import json
    import os
    import subprocess
    import sys
    env = {**os.environ, "XLA_FLAGS": ""}
    out = subprocess.run([sys.executable, "-c", _ESTIMATOR_GRADIENT], capture_output=True,
                         text=True, env=env, check=True, cwd=pathlib.Path(__file__).parents[1])
    data = json.loads(out.stdout.splitlines()[-1])
    jac, fd = np.asarray(data["jac"]), np.asarray(data["fd"])
    assert np.all(np.isfinite(jac)) and np.all(np.isfinite(fd))
    assert np.max(np.abs(jac - fd)) < 1e-5 * max(1.0, np.max(np.abs(fd)))


def test_estimator_refuses_bad_settings():
    from optimize import objectives
    with pytest.raises(ValueError, match="payload_kg"):
        objectives.Estimator(dynamics=True, payload_kg=-1.0)
    with pytest.raises(ValueError, match="limb_limb"):
        objectives.Estimator(clearances=True, gaps=cl.Gaps(limb_limb=-2.0))
    with pytest.raises(ValueError, match="width"):
        objectives.Estimator(clearances=True, carriage=cl.Carriage(width=float("nan")))
