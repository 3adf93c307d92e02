"""The optimisation's first-natural-frequency measure (`objectives.first_frequency_at`,
`Estimator.dynamics`): a smooth lower bound of the exact minimum over poses and modes, its
normalised constraint, and its gradient through the optimiser's own compiled programs.

References: the modal solve's own lowest frequencies (`mechanism.compliant.modes.modes_at`) at the
same equilibria; central differences of the values-only program for the gradient."""

import math
import time

import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import modes
from optimize import objectives
from optimize.optimizer import Problem
from optimize.parametrization import Parametrization


LOAD = objectives.load_wrench()          # the paper's 27 N along -z
PAYLOAD_KG = 2.752                       # the same 27 N read as a mass (27 / 9.81 kg)
POSES = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0],          # home: the equal lateral pair
                  [3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                  [0.0, -2.0, 2.0, 0.0, 0.0, 0.0],
                  [1.0, 1.0, -1.0, 0.01, 0.0, 0.005]])      # mm, rad


@pytest.mark.parametrize("payload_kg", [0.0, PAYLOAD_KG])
def test_first_frequency_measure_bounds_the_minimum(payload_kg):
    # The measure is a smooth minimum over the poses and their lowest modes: at or below the
    # exact lowest frequency, by at most T ln(count); solving the equilibria itself or taking
    # them solved gives the same value.
    # The reference: each pose's modes on its own (single-pose calls: see
    # objectives._lowest_frequencies on batched LAPACK calls on a small CPU).
    d = mech.paper_design("b")
    eq = mech.solve_inverse(d, POSES, LOAD)
    f = np.stack([np.asarray(modes.modes_at(d, mech.solve_inverse(d, pose, LOAD), payload_kg,
                                            n_modes=objectives.FREQUENCY_MODES).frequencies_hz)
                  for pose in POSES])
    value, ok = objectives.first_frequency_at(d, None, None, payload_kg, eq=eq)
    solved, solved_ok = objectives.first_frequency_at(d, POSES, LOAD, payload_kg)
    lowest = f[:, 0].min()
    bias = objectives.FREQUENCY_TEMPERATURE_HZ * math.log(f.size)
    assert bool(ok) and bool(solved_ok)
    assert lowest - bias <= float(value) <= lowest
    assert float(solved) == pytest.approx(float(value), rel=1e-12)
    assert f[0, 1] - f[0, 0] < 1e-6 * f[0, 0]        # the equal pair at home (three-fold)
    assert (80.0 < lowest < 100.0) if payload_kg else (400.0 < lowest < 520.0)


def test_first_frequency_constraint_is_normalised_and_needs_its_limit():
    # 1 - f / limit, after the micro stroke's place, named in the problem's list; a first
    # frequency without a limit is an error, and the existing constraints are unchanged.
    n_margins = len(objectives.margin_names(mech.paper_design("b")))
    fields = {name: jnp.asarray(1.0) for name in objectives.Measures._fields}
    m = objectives.Measures(**{**fields, "margins": jnp.zeros(n_margins),
                               "micro_stroke": None, "first_frequency": jnp.asarray(72.0),
                               "clearance": None, "max_strut_stress": None,
                               "pose_stiffness": None, "reduced_share": None,
                               "capacity_stress": None})
    limits = objectives.Limits(500.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="min_frequency"):
        objectives.constraints(m, limits)
    g = np.asarray(objectives.constraints(m, limits._replace(min_frequency=80.0)))
    plain = np.asarray(objectives.constraints(m._replace(first_frequency=None), limits))
    assert g[-1] == pytest.approx(1.0 - 72.0 / 80.0, rel=1e-14)
    np.testing.assert_array_equal(g[:-1], plain)
    both = np.asarray(objectives.constraints(m._replace(micro_stroke=jnp.asarray(0.5)),
                                             limits._replace(min_frequency=80.0)))
    assert both[-2] == -0.5 and both[-1] == g[-1]
    par = Parametrization(mech.paper_design("b"))
    est = objectives.Estimator(micro=True, dynamics=True)
    names = Problem(par, limits, 1.0, est).constraint_names
    assert names[-3:] == ["micro_stroke", "first_frequency", "correction_eps"]
    assert len(names) == len(both) + 1
    assert "first_frequency" not in Problem(par, limits, 1.0).constraint_names


@pytest.mark.slow
@pytest.mark.heavy
def test_first_frequency_constraint_gradient_against_finite_differences():
    """The first-frequency constraint's gradient through the optimiser's compiled value-and-
    gradient program (the augmented Lagrangian at lam = e_i, mu = 1e-9, less that at lam = 0,
    as in test_optimize) against fourth-order central differences of the values-only program
    along a random direction in u, with the loaded structure (b)'s modes (2.752 kg) at 8 checking
    poses; every other constraint and the objective checked alike.

    The step is 4e-4, not test_optimize's 1e-4: the frequencies carry the equilibria's
    convergence noise, a few 1e-10 of the constraint, which at 1e-4 is already 1.6e-5 of its
    derivative. Measured here (derivative 0.2235339374 by AD): the differences at steps
    2.5e-5, 5e-5, 1e-4, 2e-4, 4e-4, 8e-4 were off by 5.8e-5, 2.4e-5, 1.6e-5, 8.2e-6, 1.3e-6,
    5.8e-7 relative, settling on the AD value as the noise / step falls; fourth- and
    second-order differences agree to 4e-7 at 8e-4, so truncation is far below."""
    t0 = time.perf_counter()
    b = mech.paper_design("b")
    par = Parametrization(b)
    limits = objectives.reference_limits()._replace(min_frequency=80.0)
    est = objectives.Estimator(n_theta=2, n_phi=2, n_samples=3, dynamics=True,
                               payload_kg=PAYLOAD_KG)
    u0 = par.from_design(b)
    _, _, m0 = Problem(par, limits, 1.0, est).evaluate(u0, math.inf)
    problem = Problem(par, limits, float(m0.workspace), est)
    names = ["objective"] + problem.constraint_names
    k = names.index("first_frequency")
    rng = np.random.default_rng(5)
    u = np.asarray(u0) + 0.05 * rng.standard_normal(len(u0))   # off the symmetric start
    v = rng.standard_normal(len(u0))
    eps, mu, h = float(m0.smooth_max_correction), 1e-9, 4e-4
    n = len(problem.constraint_names)

    def grad(lam):
        value, g, _ = problem.objective(u, lam, mu, eps, 0.0)
        assert np.isfinite(value)
        return np.asarray(g)

    def values(x):
        f, g, m = problem.evaluate(x, eps)
        assert bool(m.converged)
        return np.concatenate([[float(f)], np.asarray(g)])

    fd = (8 * (values(u + h * v) - values(u - h * v))
          - (values(u + 2 * h * v) - values(u - 2 * h * v))) / (12 * h)
    t_values = time.perf_counter() - t0
    g0 = grad(np.zeros(n))
    ad = np.array([g0 @ v] + [(grad(np.eye(n)[i]) - g0) @ v for i in range(n)])
    t_all = time.perf_counter() - t0
    scale = max(np.max(np.abs(fd)), 1e-12)
    errors = np.abs(ad - fd) / np.maximum(np.abs(fd), 1e-3 * scale)
    print(f"\nfirst frequency {float(m0.first_frequency):.3f} Hz at (b); d constraint / dv: "
          f"AD {ad[k]:.10e}, FD {fd[k]:.10e}, relative error {errors[k]:.2e}; worst other "
          f"{np.max(np.delete(errors, k)):.2e}; {t_values:.0f} s to the differences, "
          f"{t_all:.0f} s in all")
    assert abs(fd[k]) > 1e-3                                   # the frequency does move
    for name, a, f in zip(names, ad, fd, strict=True):
        assert abs(a - f) <= 1e-5 * max(abs(f), 1e-3 * scale), (name, a, f)
