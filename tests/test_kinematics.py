import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import reference_design

import mechanism as mech
from mechanism import reference, rotation
from mechanism.analysis.workspace import random_poses


@pytest.mark.parametrize("row", reference.table2_rows(),
                         ids=lambda r: f"{r['structure']}-{r['pose']}")
def test_table2_rigid_inputs(row):
    # Source: the paper's Table II; rigid input = "input motion" - "corrected value" (both printed
    # to 1e-4 mm), with the fourth pose read as [0 2 0 0 0 1] (mechanism/geometry.py).
    inputs, real = mech.rigid_ik(reference_design(row["structure"]),
                                 mech.pose_from_degrees(row["pose"]))
    assert np.all(real)
    np.testing.assert_allclose(inputs, row["rigid"], atol=1e-4, rtol=0)


def test_decoded_geometry_check_values():
    # Source: the rigid IK checks worked out independently of this code when the paper's
    # geometry was decoded (mechanism/geometry.py), to 1e-4 mm.
    a, b = reference_design("a"), reference_design("b")
    np.testing.assert_allclose(mech.rigid_ik(a, [0, 0, 2, 0, 0, 0])[0], -3.4771, atol=5e-5)
    np.testing.assert_allclose(mech.rigid_ik(b, [0, 0, 2, 0, 0, 0])[0], -2.0799, atol=5e-5)
    np.testing.assert_allclose(
        mech.rigid_ik(a, mech.pose_from_degrees([0, 0, 0, 3, 3, 3]))[0],
        [-2.9592, -1.6780, 0.3935, 2.4768, 1.0485, -0.1137], atol=5e-5)


def test_home_is_zero_input_and_limbs_keep_their_length():
    for layout in "ab":
        d = reference_design(layout)
        np.testing.assert_allclose(mech.rigid_ik(d, np.zeros(6))[0], 0.0, atol=1e-12)
        pose = mech.pose_from_degrees([1, -1, 0.5, 2, -1, 3])
        s, _ = mech.rigid_ik(d, pose)
        ends = mech.geometry.base_points(d) + np.asarray(s)[:, None] * mech.geometry.slider_directions(d)
        lengths = np.linalg.norm(mech.kinematics.platform_points_world(d, pose) - ends, axis=1)
        np.testing.assert_allclose(lengths, 100.0, rtol=1e-14)


@pytest.mark.parametrize("layout", "ab")
def test_fk_inverts_ik_over_random_poses(layout):
    d = reference_design(layout)
    poses = random_poses(d, 300, np.random.default_rng(0))
    inputs, _ = mech.rigid_ik(d, poses)
    fk = mech.rigid_fk(d, inputs)
    assert fk.pose.shape == (300, 6) and bool(jnp.all(fk.converged))
    assert int(fk.iterations.max()) <= 10
    assert float(fk.residual.max()) < 1e-11
    np.testing.assert_allclose(fk.pose, poses, atol=1e-9, rtol=0)


@pytest.mark.parametrize("layout", "ab")
def test_three_fold_symmetry_permutes_inputs(layout):
    # The paper's layouts are invariant under a 120 deg turn about z, which maps limb i to i + 2.
    d = reference_design(layout)
    turn = np.asarray(rotation.rot_z(2 * np.pi / 3))
    poses = random_poses(d, 20, np.random.default_rng(1))
    turned = []
    for p in poses:
        rot = turn @ np.asarray(rotation.euler_to_matrix(p[3:])) @ turn.T
        turned.append(np.concatenate([turn @ p[:3], rotation.matrix_to_euler(rot)]))
    s, _ = mech.rigid_ik(d, poses)
    s_turned, _ = mech.rigid_ik(d, np.array(turned))
    np.testing.assert_allclose(np.roll(np.asarray(s), 2, axis=1), s_turned, atol=1e-12)


def test_euler_roundtrip():
    angles = np.array([0.3, -0.5, 1.2])
    np.testing.assert_allclose(rotation.matrix_to_euler(rotation.euler_to_matrix(angles)), angles,
                               atol=1e-14)


def test_jacobian_matches_finite_differences_and_condition():
    d = reference_design("a")
    pose = mech.pose_from_degrees([0.5, -0.3, 0.2, 1.0, -0.5, 0.7])
    jac = np.asarray(mech.jacobian(d, pose))
    h = 1e-6
    fd = np.stack([(np.asarray(mech.rigid_ik(d, pose + h * e)[0]) -
                    np.asarray(mech.rigid_ik(d, pose - h * e)[0])) / (2 * h) for e in np.eye(6)], 1)
    np.testing.assert_allclose(jac, fd, atol=1e-7)
    # Radial sliders along OB_i at home: a pure z move needs ds = -dz * z0 / (a_i . (b_i - m_i)).
    cond = mech.condition_number(d, np.zeros(6))
    assert 1.0 < float(cond) < 100.0
    assert mech.jacobian(d, np.zeros((5, 6))).shape == (5, 6, 6)


def test_pose_outside_workspace_is_flagged_not_nan():
    d = reference_design("b")
    far = np.array([0.0, 0.0, 40.0, 0, 0, 0])  # platform lifted past the limb length
    s, real = mech.rigid_ik(d, far)
    assert not np.any(real) and np.all(np.isfinite(s))
    beyond = np.array([0.0, 0.0, 8.0, 0, 0, 0])  # real, but beyond the -5 mm stroke
    s, real = mech.rigid_ik(d, beyond)
    assert np.all(real) and not np.any(mech.within_stroke(d, s))


def test_non_finite_or_misshapen_pose_raises():
    d = reference_design("a")
    with pytest.raises(ValueError, match="non-finite"):
        mech.rigid_ik(d, [0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="non-finite"):
        mech.rigid_fk(d, [0, 0, np.inf, 0, 0, 0])
    with pytest.raises(ValueError, match=r"shape \(\.\.\., 6\)"):
        mech.rigid_ik(d, [0, 0, 1])


def test_traced_non_finite_pose_is_flagged():
    d = reference_design("a")
    _, real = jax.jit(lambda p: mech.rigid_ik(d, p))(jnp.array([0, 0, jnp.nan, 0, 0, 0]))
    assert not np.any(real)


def test_fk_reports_failure_for_unreachable_inputs():
    d = reference_design("a")
    fk = mech.rigid_fk(d, np.full(6, 80.0))  # sliders far outside any assembly
    assert not bool(fk.converged) and float(fk.residual) > 1e-6


def test_vmap_over_designs_and_poses():
    designs = mech.stack_designs([reference_design("a"), reference_design("b")])
    pose = mech.pose_from_degrees([0, 0, 2, 0, 0, 0])
    s, _ = jax.vmap(mech.rigid_ik, in_axes=(0, None))(designs, pose)
    np.testing.assert_allclose(s[:, 0], [-3.4771, -2.0799], atol=5e-5)
    fk = jax.vmap(mech.rigid_fk)(designs, s)
    np.testing.assert_allclose(fk.pose, np.broadcast_to(pose, (2, 6)), atol=1e-10)
