"""Constraints over the whole claimed workspace (`optimize.certification`) and the reduced modal
problem (`mechanism.compliant.modes.reduced_frequencies`)."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import clearance, linalg, modes
from mechanism.kinematics import condition_one, jacobian_one
from optimize import certification, objectives
from optimize.study import DATA


def test_jacobi_eigenvalues_match_lapack():
    """The LAPACK-free symmetric eigensolver against numpy's eigvalsh (an independent LAPACK
    routine) on matrices scaled as stiffnesses are (entries five orders apart), and its
    eigenvectors diagonalise the matrix."""
    rng = np.random.default_rng(3)
    for scale in (1.0, 1e5):
        a = rng.normal(size=(6, 6))
        a = a @ a.T + np.diag(np.r_[np.full(3, scale), np.ones(3)])
        w, v, off = jax.jit(linalg.jacobi_eigh)(a)
        ref = np.linalg.eigvalsh(a)
        assert np.max(np.abs(np.asarray(w) - ref)) <= 1e-13 * np.max(np.abs(ref))
        assert np.max(np.abs(np.asarray(v).T @ a @ np.asarray(v) - np.diag(w))) <= 1e-12 * ref[-1]
        assert float(off) < 1e-14


def test_condition_number_matches_the_singular_values():
    """`condition_one` (eigenvalues of J^T J by Jacobi) against numpy's SVD of the same
    Jacobian, at home and at two poses of (b)."""
    d = mech.paper_design("b")
    for pose in (np.zeros(6), np.r_[1.0, 2.0, -1.0, 0.01, 0.0, 0.02], np.r_[3.0, 0, 1, 0, 0, 0]):
        pose = jnp.asarray(pose, jnp.float64)
        jac = np.array(jacobian_one(d, pose))
        jac[:, 3:] /= float(d.platform_radius)
        sv = np.linalg.svd(jac, compute_uv=False)
        assert float(condition_one(d, pose, d.platform_radius)) == pytest.approx(
            sv[0] / sv[-1], rel=1e-12)


def _planted(center, radius):
    """A region of constant radius `radius` (a ball) and one constraint -|t - center|^2 with
    its exact gradient: its maximum over the ball is at `center` where the ball holds it, else
    at the ball's point nearest to it, radius * center / |center| (closed form)."""
    def radii(directions):
        return np.full(len(directions), radius)

    def evaluate(poses, which):
        diff = poses[:, :3] - center
        value = -np.sum(diff**2, axis=1)
        grad = np.c_[-2.0 * diff, np.zeros((len(poses), 3))]
        return grad, value[:, None], np.ones(len(poses), bool), np.zeros(len(poses), int)

    return radii, evaluate


@pytest.mark.parametrize("center", [np.array([4.0, -3.0, 2.0]), np.array([0.5, 0.8, -0.6])])
def test_worst_pose_ascent_finds_a_planted_worst_pose(center):
    """The ascent from the worst of a coarse sample reaches the closed-form maximiser: outside
    the region it ends on the boundary (the projection is what keeps it there), inside at the
    planted pose; to 1e-3 of the region's radius."""
    radius = 3.0
    radii, evaluate = _planted(center, radius)
    coarse = certification.dense_coordinates(64, per_direction=8, seed=1)
    values = evaluate(np.c_[coarse[:, 3:4] * radius * coarse[:, :3], coarse[:, 4:]], None)[1]
    start = coarse[np.argmax(values[:, 0])][None]
    found = certification.worst_poses(radii, evaluate, start, [0], iterations=40)
    norm = np.linalg.norm(center)
    expected = center if norm <= radius else radius * center / norm
    assert np.linalg.norm(found.poses[0, :3] - expected) < 1e-3 * radius
    assert found.value[0] >= values.max()


@pytest.mark.slow
def test_reduced_modes_are_exact_for_massless_limbs():
    """With limbs of negligible mass (1e-4 of their density) the platform-condensed (Guyan)
    problem is the full one: every inertia force is the platform's, so the static condensation
    loses nothing (Guyan 1965). Against the full modal solve (`modes_at`), (b) at home and one
    pose with a 1 kg payload (its first three modes: the lightened limbs' own come next)."""
    d = mech.paper_design("b")
    light = dataclasses.replace(
        d, hinge_material=dataclasses.replace(d.hinge_material,
                                              density=d.hinge_material.density * 1e-4),
        strut_material=dataclasses.replace(d.strut_material,
                                           density=d.strut_material.density * 1e-4))
    poses = np.array([np.zeros(6), [2.0, -1.0, 1.5, 0.0, 0.0, 0.0]])
    eq = mech.solve_inverse(light, poses, objectives.load_wrench())
    reduced = modes.reduced_frequencies(light, eq, 1.0, n_modes=6)
    full = mech.modes_at(light, eq, 1.0, n_modes=6)
    assert np.all(np.asarray(reduced.converged))
    # the platform's modes below the light limbs' own (at 8e4 Hz and up), to the closed-form
    # tangent's difference from the exact one (~4e-5 of its entries, `beam.closed_form_tangent`:
    # half that in a frequency)
    np.testing.assert_allclose(reduced.frequencies_hz[:, :3], full.frequencies_hz[:, :3],
                               rtol=2e-5)


@pytest.mark.slow
@pytest.mark.parametrize("name", ["b", "buildable"])
def test_reduced_modes_within_their_bound(name):
    """With the paper's payload the reduced first frequency lies above the full one (a
    Rayleigh-Ritz reduction bounds it from above) and within `REDUCED_BOUND` of it, at the loop's
    checking poses of (b) and of the committed buildable design."""
    d = mech.paper_design("b") if name == "b" else mech.load_design(DATA / f"{name}.json")
    poses = objectives.design_checking_poses(d)
    eq = mech.solve_inverse(d, poses, objectives.load_wrench())
    reduced = modes.reduced_frequencies(d, eq, objectives.PAYLOAD_KG, n_modes=1)
    full = mech.modes_at(d, eq, objectives.PAYLOAD_KG, n_modes=1)
    rel = np.asarray(reduced.frequencies_hz[:, 0]) / np.asarray(full.frequencies_hz[:, 0]) - 1
    assert np.all(rel >= -1e-9)
    assert np.max(rel) <= modes.REDUCED_BOUND


def test_bad_certification_input_is_refused():
    """An orientation range the design cannot reach names the design and the range; limits the
    constraints need must be set."""
    b = mech.paper_design("b")
    limits = objectives.reference_limits()._replace(min_frequency=70.0, min_pose_stiffness=300.0)
    with pytest.raises(ValueError, match=r"'paper \(b\)'.*orientation range \+-0.45 rad"):
        certification.certify(b, limits, dataclasses.replace(certification.CERTIFIED,
                                                             orientation_range=0.45),
                              name="paper (b)", n_poses=512)
    with pytest.raises(ValueError, match="min_frequency"):
        certification.certify(b, limits._replace(min_frequency=float("nan")), n_poses=512)
    with pytest.raises(ValueError, match="orientation_range"):
        objectives.Estimator(orientation_range=-0.1)
    with pytest.raises(ValueError, match="reduced_modes"):
        objectives.Estimator(reduced_modes=True)


@pytest.mark.slow
@pytest.mark.heavy   # 120 s on one worker of the default run: certify's programs compile
def test_certification_flags_a_design_infeasible_between_the_loop_poses():
    """Built case: structure (b) with its limb-platform gap set 5 um below the least clearance
    at the loop's 64 checking poses, so the loop's poses all meet it; the certification's dense
    set and ascent find poses of its region (the boundary, between the rays) where the gap is
    smaller, report the row infeasible and name that clearance, at a pose that is not one of the
    loop's."""
    b = mech.paper_design("b")
    poses = objectives.design_checking_poses(b)
    eq = mech.solve_inverse(b, poses, objectives.load_wrench())
    at_loop = np.asarray(clearance.equilibrium_clearances(b, eq).limb_platform)
    gap = float(at_loop.min()) - 0.005
    estimator = dataclasses.replace(certification.CERTIFIED, dynamics=False, pose_stiffness=False,
                                    gaps=clearance.Gaps(limb_platform=gap))
    cert = certification.certify(b, objectives.reference_limits(), estimator, n_poses=512,
                                 name="(b), gap at its loop poses")
    assert np.all(at_loop >= gap)
    assert not cert.feasible
    assert cert.worst_constraint == "clearance_limb_platform"
    assert cert.values["clearance_limb_platform"] < gap
    worst = np.asarray(cert.worst_poses["clearance_limb_platform"])
    assert np.min(np.linalg.norm(poses - worst, axis=1)) > 1e-3


@pytest.mark.slow
@pytest.mark.heavy   # 60 s on one worker of the default run
def test_reduced_modes_derivatives_match_central_differences():
    """The reduced frequencies' and stiffness eigenvalues' derivatives (the shapes held: the
    envelope theorem and one adjoint solve) against central differences of the whole chain
    (the inverse solve, the condensation, the 6 x 6 eigenproblems) in the hinge radius, the
    platform radius and the poses' height, at two poses of (b) and at home (where the lateral
    pair is repeated: the pair's sum is what is compared there). Steps 1e-5 and 1e-4 mm:
    truncation and round-off below 1e-6 of each derivative."""
    b = mech.paper_design("b")
    poses = jnp.asarray(np.r_[objectives.design_checking_poses(b)[[3, 40]], np.zeros((1, 6))])

    def f(hinge, platform, dz):
        d = dataclasses.replace(b, hinge_radius=hinge, platform_radius=platform)
        eq = mech.solve_inverse(d, poses.at[:, 2].add(dz), objectives.load_wrench())
        r = modes.reduced_frequencies(d, eq, objectives.PAYLOAD_KG)
        return jnp.concatenate([jnp.sum(r.frequencies_hz, axis=1),
                                jnp.sum(r.scaled_stiffness, axis=1), r.frequencies_hz[:2, 0]])

    x = (jnp.float64(b.hinge_radius), jnp.float64(b.platform_radius), jnp.float64(0.0))
    jac = jax.jit(jax.jacrev(f, argnums=(0, 1, 2)))(*x)
    values = jax.jit(f)
    for i, h in enumerate((1e-5, 1e-4, 1e-4)):
        up, down = list(x), list(x)
        up[i], down[i] = up[i] + h, down[i] - h
        fd = (np.asarray(values(*up)) - np.asarray(values(*down))) / (2 * h)
        np.testing.assert_allclose(np.asarray(jac[i]), fd, rtol=1e-6, atol=1e-6)
