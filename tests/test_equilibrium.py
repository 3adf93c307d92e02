import dataclasses

import jax
import numpy as np
import pytest

import mechanism as mech
from mechanism import beam, limb, reference


LOAD = mech.reference.paper_load()   # the paper's 27 N along -z (Section IV), N and N*mm


def design(layout):
    return mech.paper_design(layout, elements_per_hinge=4, elements_per_strut=1)


def table2_poses(layout):
    return mech.pose_from_degrees([r["pose"] for r in reference.table2_rows()
                                   if r["structure"] == layout])


@pytest.fixture(scope="module", params=["a", "b"])
def solved(request):
    d = design(request.param)
    poses = table2_poses(request.param)
    return d, poses, {f: mech.solve_inverse(d, poses, load=f * LOAD) for f in (0.0, 1.0)}


def test_every_table2_pose_converges(solved):
    _, _, results = solved
    for r in results.values():
        assert bool(np.all(r.converged)), r.residual
        assert float(np.max(r.residual)) <= mech.SolverConfig().tol
        assert int(np.max(r.iterations)) <= 12
        assert np.all(np.isfinite(r.hinge_stress)) and np.all(r.hinge_stress > 0)


def test_forward_of_inverse_is_the_target(solved):
    d, poses, results = solved
    for f, r in results.items():
        fwd = mech.solve_forward(d, r.inputs, load=f * LOAD)
        assert bool(np.all(fwd.converged))
        np.testing.assert_allclose(fwd.pose, poses, atol=1e-9, rtol=0)


def test_pure_z_poses_have_equal_corrections_on_all_limbs(solved):
    _, _, results = solved
    for r in results.values():
        corrected = np.asarray(r.corrected)[:3]  # the three pure-z poses
        np.testing.assert_allclose(corrected, corrected[:, :1] * np.ones((1, 6)), atol=1e-10)


def test_home_unloaded_is_stress_free():
    d = design("a")
    poses = np.zeros((6, 6))
    r = mech.solve_inverse(d, poses)
    np.testing.assert_allclose(r.inputs, 0.0, atol=1e-12)
    np.testing.assert_allclose(r.hinge_stress, 0.0, atol=1e-6)


def _dense_linear_platform_stiffness(d):
    """Independent path: dense assembly of `beam.linear_stiffness` over each straight home limb,
    the platform node carried on its lever arm, Schur complement in numpy."""
    mesh = limb.limb_mesh(d)
    total = np.zeros((6, 6))
    for i in range(6):
        axes = np.asarray(mesh.axes[i])
        n_e = mesh.props.length.shape[0]
        k = np.zeros((6 * (n_e + 1), 6 * (n_e + 1)))
        for e in range(n_e):
            props = jax.tree_util.tree_map(lambda x: x[e], mesh.props)
            ke = np.asarray(beam.to_global(props.local_stiffness, axes))
            k[6 * e:6 * e + 12, 6 * e:6 * e + 12] += ke
        lever = np.asarray(mesh.platform_points[i])
        t = np.eye(6)
        t[:3, 3:] = -np.array([[0, -lever[2], lever[1]], [lever[2], 0, -lever[0]],
                               [-lever[1], lever[0], 0]])
        q = slice(6, 6 * n_e)
        p = slice(6 * n_e, 6 * n_e + 6)
        schur = k[p, p] - k[p, q] @ np.linalg.solve(k[q, q], k[q, p])
        total += t.T @ schur @ t
    return total


@pytest.mark.parametrize("layout", "ab")
def test_tangent_at_home_equals_the_linear_model(layout):
    d = design(layout)
    stiffness, ok = mech.platform_stiffness(d)
    assert bool(ok)
    expected = _dense_linear_platform_stiffness(d)
    # Round-off level: the forward solve at home stops within 1e-7 N of balance.
    np.testing.assert_allclose(stiffness, expected, rtol=0, atol=1e-9 * np.abs(expected).max())
    assert np.all(np.linalg.eigvalsh(0.5 * (expected + expected.T)) > 0)


def test_small_load_deflection_matches_linear_model():
    d = design("b")
    inputs = np.zeros((6, 6))
    r = mech.solve_forward(d, inputs, load=LOAD)
    lin = mech.linear_forward(d, inputs, load=LOAD)
    dz = float(r.pose[0, 2])
    assert dz < 0 and dz == pytest.approx(float(lin[0, 2]), rel=1e-3)


def test_solver_methods_reach_the_same_equilibrium(solved):
    d, poses, results = solved
    full = mech.solve_inverse(d, poses, load=LOAD, config=mech.SolverConfig(tangent="exact", refresh="always"))
    assert bool(np.all(full.converged))
    np.testing.assert_allclose(full.inputs, results[1.0].inputs, atol=1e-10)
    assert int(np.max(full.iterations)) <= int(np.max(results[1.0].iterations))


def test_bad_input_is_flagged_or_refused():
    d = design("a")
    poses = table2_poses("a").copy()
    poses[0] = [0.0, 0.0, 40.0, 0.0, 0.0, 0.0]  # beyond the limb length: no assembly
    r = mech.solve_inverse(d, poses)
    assert not bool(r.converged[0]) and bool(np.all(r.converged[1:]))
    with pytest.raises(ValueError, match="non-finite"):
        mech.solve_inverse(d, np.full((6, 6), np.nan))
    with pytest.raises(ValueError, match="wrench"):
        mech.solve_inverse(d, table2_poses("a"), load=[0.0, 27.0])
    with pytest.raises(ValueError, match="tangent"):
        mech.SolverConfig(tangent="secant")
    with pytest.raises(ValueError, match="tangent_refresh"):
        mech.SolverConfig(tangent_refresh=0)


def test_vmap_over_designs():
    designs = mech.stack_designs([design("a"), design("b")])
    poses = table2_poses("a")
    both = jax.vmap(lambda dd: mech.solve_inverse(dd, poses, load=LOAD))(designs)
    for k, layout in enumerate("ab"):
        one = mech.solve_inverse(design(layout), poses, load=LOAD)
        np.testing.assert_allclose(both.inputs[k], one.inputs, atol=1e-10)


def test_shear_switch_changes_little_and_in_the_right_direction():
    d = design("a")
    poses = table2_poses("a")
    timo = mech.solve_inverse(d, poses, load=LOAD)
    euler = mech.solve_inverse(d, poses, load=LOAD, model=mech.BeamModel(shear=False))
    diff = np.abs(np.asarray(timo.corrected) - np.asarray(euler.corrected))
    assert 0 < diff.max() < 0.1 * np.abs(np.asarray(timo.corrected)).max()


def test_rigid_limit_of_short_slender_hinges():
    # Derivation: at zero load a slender hinge (bending stiffness -> 0) bends into a curve whose
    # effective pivot sits inside the hinge, not at the limb's end point as rigid IK assumes. The
    # limb's end-to-end length then falls short by O(l_f phi^2) for a limb rotation phi, so the
    # pure-z corrections are kinematic and vanish linearly with the hinge length l_f (strut
    # lengthened to keep L); the elastic part, O(r_f^4 / l_f), is negligible at r_f = 0.1 mm.
    base = design("a")
    poses = np.zeros((6, 6))
    poses[:, 2] = 2.0
    corrections = []
    for lf in (12.0, 6.0, 3.0):
        for rf in (0.1, 0.2):
            d = dataclasses.replace(base, hinge_radius=rf, hinge_length=lf,
                                    strut_length=100.0 - 2 * lf)
            r = mech.solve_inverse(d, poses)
            assert bool(np.all(r.converged))
            corrections.append(float(r.corrected[0, 0]))
    c = np.array(corrections).reshape(3, 2)
    np.testing.assert_allclose(c[:, 0], c[:, 1], rtol=0.03)  # independent of the stiffness
    rates = np.log2(c[:-1, 0] / c[1:, 0])
    np.testing.assert_allclose(rates, 1.0, atol=0.05)
    # The paper's hinges (r_f = 0.9 mm) add an elastic part on top of the kinematic one.
    stiff = mech.solve_inverse(base, poses)
    assert abs(float(stiff.corrected[0, 0])) > abs(c[0, 0])


@pytest.mark.slow
@pytest.mark.parametrize("layout", "ab")
def test_poses_across_the_workspace_converge_from_the_rigid_start(layout):
    # 32 positions at 95 % of the way to the workspace boundary (zero orientation) and 32 random
    # poses with rotations up to 2 deg, all under the paper's load.
    from mechanism import workspace as W
    from mechanism.analysis.workspace import random_poses

    d = design(layout)
    ws = W.workspace(d, n_theta=4, n_phi=8)
    edge = 0.95 * np.asarray(ws.radii)[:, None] * np.asarray(ws.directions)
    poses = np.concatenate([np.hstack([edge, np.zeros_like(edge)]),
                            random_poses(d, 32, np.random.default_rng(7))])
    r = mech.solve_inverse(d, poses, load=LOAD)
    assert bool(np.all(r.converged)), np.asarray(r.residual)[~np.asarray(r.converged)]
    fwd = mech.solve_forward(d, r.inputs, load=LOAD)
    assert bool(np.all(fwd.converged))
    np.testing.assert_allclose(fwd.pose, poses, atol=1e-9, rtol=0)


@pytest.mark.slow
def test_batch_spread_over_devices_matches_one_device():
    # With several CPU devices (XLA_FLAGS, set before JAX starts: hence a fresh process) a batch
    # is split over them (shard_map over a 2-device mesh); the poses solved must not change.
    import json
    import os
    import subprocess
    import sys

    from mechanism.analysis.workspace import random_poses
    design = mech.paper_design("b")
    poses = random_poses(design, 40, np.random.default_rng(7))
    load = LOAD.tolist()
    code = ("import json, sys, numpy as np, jax, mechanism as mech\n"
            "assert jax.local_device_count() == 2\n"
            "poses = np.array(json.loads(sys.stdin.read()))\n"
            f"eq = mech.solve_inverse(mech.paper_design('b'), poses, load={load})\n"
            "print(json.dumps([np.asarray(eq.inputs).tolist(), bool(np.all(eq.converged))]))\n")
    env = {**os.environ, "XLA_FLAGS": os.environ.get("XLA_FLAGS", "")
           + " --xla_force_host_platform_device_count=2"}
    run = subprocess.run([sys.executable, "-c", code], input=json.dumps(poses.tolist()),
                         capture_output=True, text=True, env=env, check=True)
    spread, converged = json.loads(run.stdout.splitlines()[-1])
    ours = mech.solve_inverse(design, poses, load=load)
    assert converged and bool(np.all(ours.converged))
    np.testing.assert_allclose(np.array(spread), np.asarray(ours.inputs), atol=1e-12, rtol=0)


def test_concrete_batch_inside_an_outer_jit():
    # Closed-over concrete poses solved inside someone else's jit (chunks then trace into it):
    # the same corrected values as the eager batched call.
    d = design("b")
    poses = table2_poses("b")[:3]
    eager = mech.solve_inverse(d, poses, load=LOAD).corrected
    inside = jax.jit(lambda s: s * mech.solve_inverse(d, poses, load=LOAD).corrected)(1.0)
    np.testing.assert_allclose(inside, eager, rtol=0, atol=1e-12)
