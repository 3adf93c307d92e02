"""Implicit derivatives against central finite differences (mechanism.gradcheck), float64.

The reference is finite differences of the same quantities from separate converged solves at
perturbed parameters: independent of the implicit-differentiation code under test. The checker
sweeps steps 1e-2 .. 1e-6 (relative to each parameter's magnitude, at least 1 in its unit) with
2nd- and 4th-order central stencils and reports the best per group with its step. The full study
(10 random cases for every quantity) is `python -m experiments.check_gradients`; here run the
rigid quantities on 10 cases and a one-case variant of the compliant ones.
"""

import jax
import jax.numpy as jnp
import numpy as np

import mechanism as mech
from experiments import check_gradients as study
from mechanism import gradcheck


def test_checker_finds_a_wrong_derivative():
    # A derivative 1 % off (custom rule) is reported at 1e-2; the exact one at round-off.
    def exact(y):
        return jnp.sin(y) * y[::-1]

    @jax.custom_jvp
    def wrong(y):
        return exact(y)

    wrong.defjvp(lambda p, t: (exact(p[0]), 1.01 * jax.jvp(exact, p, t)[1]))
    x = jnp.array([0.3, -1.1, 2.0])
    bad = gradcheck.worst(gradcheck.check_gradients(wrong, x))[1]
    good = gradcheck.worst(gradcheck.check_gradients(exact, x))[1]
    assert 0.005 < bad.error < 0.02, bad
    assert good.error < 1e-10, good


def test_workspace_volume_gradient_matches_finite_differences():
    # 10 random designs, every design group; the strokes move the boundary.
    for i, (design, _, _) in enumerate(study.cases(10, seed=1)):
        report = study.check_workspace(design)
        name, check = gradcheck.worst(report)
        assert check.error <= study.BAR, (i, name, check)
        assert abs(report["stroke_max"].ad) > 1.0, report["stroke_max"]


def _rigid_fk_pose(params):
    design, inputs = params
    return mech.rigid_fk(design, inputs).pose


def test_rigid_fk_gradient_matches_finite_differences():
    for i, (design, pose, _) in enumerate(study.cases(10, seed=2)):
        inputs = np.asarray(mech.rigid_ik(design, pose)[0])
        report = gradcheck.check_gradients(_rigid_fk_pose, (design, inputs), floor=study.FLOOR)
        name, check = gradcheck.worst(report)
        assert check.error <= study.BAR, (i, name, check)


def _inverse_quantities(params):
    design, pose, load = params
    inverse = mech.solve_inverse(design, pose, load=load, config=study.TOL)
    return {"corrected": inverse.corrected, "peak_hinge_stress": jnp.max(inverse.hinge_stress)}


def test_inverse_gradients_match_finite_differences_one_case():
    # The fast variant of experiments.check_gradients: one random case, forward mode.
    design, pose, load = study.cases(1, seed=4)[0]
    report = gradcheck.check_gradients(_inverse_quantities, (design, pose, load), mode="forward",
                                       floor=study.FLOOR)
    assert len(report) == 2 * 18          # 16 design groups, pose, load; two outputs
    name, check = gradcheck.worst(report)
    assert check.error <= study.BAR, (name, check)


def test_gradient_through_vmap_equals_per_pose_gradients():
    # d/dposes of sum_k <c, corrected_k> over a batch of 64 poses (reverse mode through vmap,
    # chunks and jit) against single-pose gradients; one unreachable pose in the batch gets a
    # zero gradient and converged=False, and poisons nothing.
    design = mech.paper_design("b")
    rng = np.random.default_rng(5)
    poses = np.concatenate([rng.uniform(-1.5, 1.5, (64, 3)),
                            np.deg2rad(rng.uniform(-1, 1, (64, 3)))], axis=1)
    poses[17] = [0.0, 0.0, 60.0, 0.0, 0.0, 0.0]        # far beyond reach
    c = jnp.asarray(rng.normal(size=6))
    config = mech.SolverConfig(max_iterations=10)

    def objective(p):
        eq = mech.solve_inverse(design, p, load=study.LOAD, config=config)
        return jnp.sum(eq.corrected @ c), eq.converged

    gradient = jax.jit(jax.grad(objective, has_aux=True))
    batch, flags = gradient(jnp.asarray(poses))
    assert np.all(np.isfinite(batch))
    assert not flags[17] and int(np.sum(flags)) == 63
    np.testing.assert_array_equal(np.asarray(batch[17]), 0.0)
    for k in (0, 16, 18, 63):
        single, ok = gradient(jnp.asarray(poses[k]))
        assert ok
        np.testing.assert_allclose(batch[k], single, rtol=1e-10, atol=1e-14)
