"""Implicit derivatives against central finite differences (mechanism.core.gradcheck), float64.

The reference is finite differences of the same quantities from separate converged solves at
perturbed parameters: independent of the implicit-differentiation code under test. The checker
sweeps steps 1e-2 .. 1e-6 (relative to each parameter's magnitude, at least 1 in its unit) with
2nd- and 4th-order central stencils and reports the best per group with its step. The full study
(10 random cases for every quantity) is `python -m experiments.check_gradients`; the tests run
10 random cases per quantity too (the compliant quantities on the study's own cases).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import gradcheck
from mechanism.analysis import derivative_cases as study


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


def test_stencils_are_exact_to_their_order():
    # A central stencil of order p differentiates polynomials of degree <= p exactly (its error
    # is a multiple of h^p f^(p+1)): y^4 with orders 4 and 6, y^6 only with 6, even at step 0.1.
    x = jnp.array([0.7, -1.3])
    for degree, exact_orders in ((2, (2, 4, 6)), (4, (4, 6)), (6, (6,))):
        for order in (2, 4, 6):
            check = gradcheck.worst(gradcheck.check_gradients(
                lambda y, k=degree: y ** k, x, steps=(1e-1,), orders=(order,)))[1]
            assert (check.error < 1e-12) == (order in exact_orders), (degree, order, check)


@pytest.mark.slow
@pytest.mark.heavy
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


@pytest.mark.slow
@pytest.mark.heavy
def test_compliant_gradients_match_finite_differences():
    # experiments.check_gradients on the first 2 of its 10 random cases (one per structure, every
    # float parameter perturbed, six-component loads; the experiment runs all 10, the suite 2 to
    # stay within its time): forward-solve pose, corrected inputs, peak hinge stress and platform
    # stiffness, forward mode, each against central differences for every group (29 design
    # fields, pose, inputs, load).
    for i, case in enumerate(study.cases(2)):
        report = study.check_mechanism(case)
        # 29 design fields (yield strengths, densities, the platform thickness and the PZT stroke
        # limits included: zero derivatives for the statics' mass fields; the six as-built error
        # fields too: zero for these drawings, whose models do not carry them, checked on an
        # as-built machine by tests/test_as_built.py), pose, inputs, load
        assert len(report) == 4 * 32
        name, check = gradcheck.worst(report)
        assert check.error <= study.BAR, (i, name, check)
        # the derivatives compared are not all zero: the load moves every quantity
        for quantity in study.QUANTITIES:
            assert abs(report[f"{quantity}:3"].ad) > 0, (i, quantity)


@pytest.mark.slow
@pytest.mark.heavy
def test_gradient_through_vmap_equals_per_pose_gradients():
    # The design gradient of sum_k |corrected_k|^2 over a batch of 64 poses (reverse mode through
    # vmap, chunks and jit: the benchmark's gradient) equals the sum of the 64 single-pose
    # gradients; one unreachable pose in the batch has converged=False and a zero gradient of its
    # own, and poisons nothing.
    design = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), mech.paper_design("b"))
    rng = np.random.default_rng(5)
    poses = np.concatenate([rng.uniform(-1.5, 1.5, (64, 3)),
                            np.deg2rad(rng.uniform(-1, 1, (64, 3)))], axis=1)
    poses[17] = [0.0, 0.0, 60.0, 0.0, 0.0, 0.0]        # far beyond reach
    batch, flags = study.objective_gradient(design, jnp.asarray(poses))
    assert not flags[17] and int(np.sum(flags)) == 63
    singles = [study.objective_gradient(design, jnp.asarray(poses[k:k + 1]))
               for k in range(64)]
    assert [bool(ok[0]) for _, ok in singles] == list(np.asarray(flags))
    assert all(np.all(np.asarray(g) == 0.0) for g in jax.tree_util.tree_leaves(singles[17][0]))
    total = jax.tree_util.tree_map(lambda *g: sum(g), *[g for g, _ in singles])
    for name, b, t in zip(gradcheck.leaf_groups(design), jax.tree_util.tree_leaves(batch),
                          jax.tree_util.tree_leaves(total), strict=True):
        assert np.all(np.isfinite(b)), name
        np.testing.assert_allclose(b, t, rtol=1e-10, atol=1e-10 * np.max(np.abs(t)), err_msg=name)
    assert np.max(np.abs(batch.hinge_radius)) > 0
