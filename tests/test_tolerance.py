"""Tolerances and the as-built error budget (`mechanism.bench.tolerance`): first-order sensitivities
against closed-form motions of the rigid mechanism and the scaling of linear elasticity, and
against Monte Carlo over drawn machines."""

import functools

import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import tolerance as tol


LOAD = mech.reference.paper_load()


@functools.lru_cache(maxsize=None)
def _budget(name="b"):
    design = mech.paper_design(name)
    poses = np.concatenate([np.zeros((1, 6)), mech.workspace.random_poses(
        design, 3, 2, 2.0, 2.0 * mech.units.DEG)])
    return design, poses, tol.error_budget(design, poses, LOAD)


def _columns(group):
    start = sum(n for g, n in list(tol.GROUPS.items())[:list(tol.GROUPS).index(group)])
    return slice(start, start + tol.GROUPS[group])


def test_common_deviations_move_the_platform_as_by_hand():
    """Rigid motions by hand, at each pose (home and three random ones):
    - every strut 0.01 mm longer: at home the platform rises by L dl / z0 (the limbs' vertical
      share), nothing else;
    - every base point shifted by d: the whole mechanism shifts, the platform by d, no rotation;
    - every platform point shifted by d in the platform frame: the centre moves by -R d."""
    design, poses, budget = _budget()
    s = budget.sensitivity
    z0 = float(mech.geometry.home_height(design))
    struts = s[0][:, _columns("strut_lengths")] @ np.full(6, 0.01)
    np.testing.assert_allclose(struts, [0, 0, 100.0 * 0.01 / z0, 0, 0, 0], atol=1e-15)
    d = np.array([0.003, -0.007, 0.005])
    for k, pose in enumerate(poses):
        base = s[k][:, _columns("base_points")] @ np.tile(d, 6)
        np.testing.assert_allclose(base, [*d, 0, 0, 0], atol=1e-14)
        rotation = np.asarray(mech.rotation.euler_to_matrix(jnp.asarray(pose[3:])))
        plat = s[k][:, _columns("platform_points")] @ np.tile(d, 6)
        np.testing.assert_allclose(plat, [*(-rotation @ d), 0, 0, 0], atol=1e-14)


def test_moduli_scale_the_load():
    """Both moduli 1 + e times higher: every stiffness scales by 1 + e, so the equilibrium at
    the commanded inputs is that under the load divided by 1 + e (the limbs' own bending at a
    pose away from home does not scale: it is there without load). The position error per unit
    e is then -dp/d(load factor), here by central differences of the forward solve over the
    load (a step of 1e-3): to 1e-6 mm."""
    design, poses, budget = _budget()
    e = budget.sensitivity[..., _columns("hinge_modulus")][..., 0] \
        + budget.sensitivity[..., _columns("strut_modulus")][..., 0]
    h = 1e-3
    up, down = (np.asarray(mech.solve_forward(design, budget.inputs, f * LOAD).pose)
                for f in (1 + h, 1 - h))
    np.testing.assert_allclose(e[:, :3], -(up - down)[:, :3] / (2 * h), atol=1e-6)
    assert np.abs(e[:, :3]).max() > 1e-4                      # not a vacuous comparison


def test_budget_reports_and_shares():
    """RMS and 99th percentiles positive and ordered; the group shares sum to one; the length
    tolerances dominate the position error of (b) (86 % measured: the limbs' lengths, against
    14 % for the attachment points at +-0.01 mm)."""
    _, _, budget = _budget()
    assert np.all(budget.p99_position > budget.rms_position) and np.all(budget.rms_position > 0)
    total = sum(budget.position_share.values())
    np.testing.assert_allclose(total, 1.0, rtol=1e-12)
    lengths = budget.position_share["hinge_lengths"] + budget.position_share["strut_lengths"]
    assert np.all(lengths > 0.7)


@pytest.mark.slow
@pytest.mark.heavy   # 1000 machines' compliant solves: 230 s on a shared 2-core machine
def test_monte_carlo_agrees_with_first_order():
    """1000 machines, each solved in the rigid loop closure and the compliant forward model: the
    RMS position and rotation errors within 5 % of the first-order budget's at every pose (the
    sampling error of an RMS over 1000 draws is about 2 %), and the machines' errors within
    3 % (RMS) of the linear model's on the same draws (1.2 % measured: the second order of
    errors of 6 mrad)."""
    design, poses, budget = _budget()
    mc = tol.monte_carlo(design, poses, LOAD, n_machines=1000, seed=1, inputs=budget.inputs)
    assert mc.converged and mc.max_closure < 1e-10
    np.testing.assert_allclose(mc.rms_position, budget.rms_position, rtol=0.05)
    np.testing.assert_allclose(mc.rms_rotation, budget.rms_rotation, rtol=0.05)
    linear = np.einsum("nik,mk->mni", budget.sensitivity, mc.deviations)
    assert np.sqrt(np.mean((mc.errors - linear) ** 2) / np.mean(linear**2)) < 0.03


def test_bad_tolerances_and_poses_are_refused():
    with pytest.raises(ValueError, match="hinge_radius = -0.001"):
        tol.half_widths(tol.Tolerances(hinge_radius=-0.001))
    with pytest.raises(ValueError, match="youngs_modulus = nan"):
        tol.check_tolerances(tol.Tolerances(youngs_modulus=float("nan")))
    with pytest.raises(ValueError, match="poses"):
        tol.error_budget(mech.paper_design("b"), np.zeros((2, 5)))
    with pytest.raises(ValueError, match="n_machines"):
        tol.draw(0)


def test_a_built_machine_closes_its_loops_as_the_deviations_say():
    """`tolerance.built_machine` (the deviations as an as-built Design) against `closure` (the
    deviations applied to the rigid loop on their own): the same limb length errors at any
    inputs and pose, to round-off."""
    design = mech.paper_design("a")
    deviations = tol.draw(3, seed=4)
    poses = np.array([[0.0] * 6, [1.0, -0.5, 0.3, 0.01, 0.0, -0.01]])
    for g in deviations:
        built = tol.built_machine(design, g)
        assert built.as_built
        for pose in poses:
            q = np.asarray(mech.rigid_ik(design, pose)[0])
            ours = np.asarray(mech.kinematics.limb_length_error(built, q, pose))
            theirs = np.asarray(tol.closure(design, q, pose, g[:tol.N_GEOMETRIC]))
            np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)
        assert float(built.hinge_radius) == float(design.hinge_radius) + g[-3]


def test_pose_errors_are_the_rows_pose_error_and_reject_a_shape_mismatch():
    # the batched form against the one-pose definition, row by row
    design = mech.paper_design("b")
    rng = np.random.default_rng(3)
    poses = mech.workspace.random_poses(design, 5, 1, 2.0, 0.02)
    targets = poses + rng.uniform(-1e-3, 1e-3, poses.shape)
    rows = np.stack([np.asarray(tol.pose_error(design, p, t)) for p, t in zip(poses, targets,
                                                                                strict=True)])
    np.testing.assert_allclose(tol.pose_errors(design, poses, targets), rows, rtol=0,
                               atol=1e-15)
    with pytest.raises(ValueError, match="differ in shape"):
        tol.pose_errors(design, poses, targets[:4])


def test_noise_ratios_of_errors_at_the_noise_are_one():
    # errors of exactly +-1 standard deviation on every axis: an RMS of 1 sigma (by definition)
    signs = np.where(np.random.default_rng(0).random((40, 6)) < 0.5, -1.0, 1.0)
    e = signs * np.r_[np.full(3, mech.measurements.DEFAULT_POSITION_STD),
                      np.full(3, mech.measurements.DEFAULT_ROTATION_STD)]
    position, rotation, axes = mech.measurements.noise_ratios(e)
    assert position == pytest.approx(1.0, abs=1e-12) and rotation == pytest.approx(1.0, abs=1e-12)
    np.testing.assert_allclose(axes, 1.0, atol=1e-12)
    assert mech.measurements.noise_ratios(2 * e, position_std=2 * 2e-5)[0] == pytest.approx(1.0)


def test_a_random_machine_stays_within_the_tolerance_table():
    # each drawn deviation within its tolerance (`Tolerances`), the offsets within the given
    # bound, each hinge its own radius within +-hinge_radius on top of the common one
    design, t = mech.paper_design("a"), tol.Tolerances()
    machine = tol.random_machine(design, tol.draw(1, seed=5)[0], np.random.default_rng(5), 0.02)
    assert np.max(np.abs(np.asarray(machine.base_point_errors))) <= t.attachment
    assert np.max(np.abs(np.asarray(machine.slider_offsets))) <= 0.02
    radii = np.asarray(machine.hinge_radius_errors)
    assert radii.shape == (6, 2) and np.max(np.abs(radii)) <= t.hinge_radius
    assert len(np.unique(radii)) == 12
    assert abs(float(machine.hinge_radius - design.hinge_radius)) <= t.hinge_radius
    plain = tol.random_machine(design, tol.draw(1, seed=5)[0], np.random.default_rng(5),
                               hinge_radii=False)
    assert np.all(np.asarray(plain.hinge_radius_errors) == 0)
