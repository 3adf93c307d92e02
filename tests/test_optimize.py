"""The optimisation: measures and their gradients, the augmented-Lagrangian loop (one step,
checkpoints and resume, a failed solve), the Pareto tools and the baselines.

One small problem is shared by every test here (its programs compile once): structure (b)'s
parameters, a loop estimator of 8 rays (`SMALL`)."""

import functools
import math

import jax
import numpy as np
import optax
import pytest
from helpers import need_package

import mechanism as mech
from optimize import objectives, pareto
from optimize.optimizer import Problem, Settings, optimize
from optimize.parametrization import Parametrization


SMALL = objectives.Estimator(n_theta=2, n_phi=4, n_samples=3)


@functools.cache
def small_problem():
    """(problem, u of (b), (b)'s loop measures): the workspace scale from the same compiled
    evaluator the problem uses (a first problem of scale 1)."""
    b = mech.paper_design("b")
    par = Parametrization(b)
    limits = objectives.reference_limits()
    u_b = par.from_design(b)
    unit = Problem(par, limits, 1.0, SMALL)
    _, _, m = unit.evaluate(u_b, math.inf)
    problem = Problem(par, limits, float(m.workspace), SMALL)
    return problem, u_b, m


def test_hypervolume_and_filter_agree_with_pymoo():
    """Our 2D hypervolume against pymoo's HV (an independent implementation), on random points
    with dominated, duplicate and out-of-reference ones; the filter keeps exactly the points no
    other dominates (checked by brute force)."""
    hv_module = need_package("pymoo.indicators.hv")
    rng = np.random.default_rng(3)
    points = np.c_[rng.uniform(0, 1000, 40), rng.uniform(0, 0.06, 40)]
    points = np.vstack([points, points[:3]])
    ref = 0.05
    theirs = hv_module.HV(ref_point=np.array([0.0, ref]))(np.c_[-points[:, 0], points[:, 1]])
    assert pareto.hypervolume(points, ref) == pytest.approx(theirs, rel=1e-12)
    keep = set(pareto.non_dominated(points).tolist())
    for i, (w, c) in enumerate(points):
        dominated = np.any((points[:, 0] >= w) & (points[:, 1] <= c)
                           & ((points[:, 0] > w) | (points[:, 1] < c)))
        assert (i in keep) == (not dominated)
    assert pareto.hypervolume(np.array([[100.0, 0.06]]), ref) == 0.0   # beyond the reference


@pytest.mark.slow
def test_stress_limited_boundary_is_where_the_stress_reaches_the_allowable():
    """The stress-limited boundary, checked by solving the loaded inverse problem there directly:
    on a stress-limited ray the peak hinge stress is the allowable (to the interpolation's
    error), and it is below it halfway; an infinite allowable gives the kinematic workspace
    (`workspace`'s rays)."""
    b = mech.paper_design("b")
    load = objectives.load_wrench()
    options = {"n_theta": 2, "n_phi": 4, "n_samples": 3, "n_refine": 3}
    ws = mech.workspace.stress_limited_workspace(b, load, 500.0, **options)
    assert bool(ws.converged) and int(ws.result) == 0
    k = np.flatnonzero(np.asarray(ws.stress_limited))
    assert len(k) > 0
    dirs, radii = np.asarray(ws.directions), np.asarray(ws.radii)
    poses = np.concatenate([radii[k, None] * dirs[k], np.zeros((len(k), 3))], axis=1)
    eq = mech.solve_inverse(b, np.concatenate([poses, 0.5 * poses]), load)
    peak = np.max(np.asarray(eq.hinge_stress), axis=(1, 2))
    np.testing.assert_allclose(peak[:len(k)], 500.0, rtol=5e-3)
    assert np.all(peak[len(k):] < 500.0)
    free = mech.workspace.stress_limited_workspace(b, load, np.inf, **options)
    kinematic = mech.workspace.workspace(b, n_theta=2, n_phi=4)
    np.testing.assert_allclose(np.asarray(free.radii), np.asarray(kinematic.radii), rtol=1e-12)
    assert not np.any(np.asarray(free.stress_limited))


def test_min_eigenvalue_derivative_on_a_repeated_eigenvalue():
    """The smallest eigenvalue's derivative where it is repeated: for K(t) = diag(1 + t, 1 + t,
    3) the exact derivative is 1 (both eigenvalues move together), where eigh's own derivative
    divides by the zero gap."""
    import jax
    import jax.numpy as jnp

    k = lambda t: jnp.diag(jnp.array([1.0, 1.0, 3.0]) + t * jnp.array([1.0, 1.0, 0.0]))  # noqa: E731
    d = jax.grad(lambda t: mech.linear_model.min_eigenvalue(k(t)))
    assert float(d(0.0)) == pytest.approx(1.0, abs=1e-12)


@pytest.mark.slow
@pytest.mark.heavy
def test_every_objective_and_constraint_gradient_against_finite_differences():
    """The gradients the optimiser uses, each against central differences of the values-only
    program (fourth order, step 1e-4 along a random direction in u). The augmented Lagrangian
    with multipliers lam = e_i and mu = 1e-9 is f + g_i + O(mu) (inside |u| < 4), so its
    gradient less that at lam = 0 is grad g_i: one compiled program gives every constraint's
    gradient, and the objective's (-workspace / scale) at lam = 0; the eps constraint carries
    the smooth max correction's."""
    problem, u0, m0 = small_problem()
    rng = np.random.default_rng(5)
    u = np.asarray(u0) + 0.05 * rng.standard_normal(len(u0))   # off the symmetric start
    v = rng.standard_normal(len(u0))
    eps, mu, h = float(m0.smooth_max_correction), 1e-9, 1e-4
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
    g0 = grad(np.zeros(n))
    ad = [g0 @ v] + [(grad(np.eye(n)[i]) - g0) @ v for i in range(n)]
    names = ["objective"] + problem.constraint_names
    scale = max(np.max(np.abs(fd)), 1e-12)
    for name, a, f in zip(names, ad, fd, strict=True):
        assert abs(a - f) <= 1e-5 * max(abs(f), 1e-3 * scale), (name, a, f)
    assert abs(fd[0]) > 1e-3 and abs(fd[-1]) > 1e-3    # workspace and correction do move


@pytest.mark.slow
@pytest.mark.heavy
def test_a_run_lowers_its_objective_keeps_margins_and_resumes_bit_for_bit(tmp_path):
    """One L-BFGS step (weak Wolfe line search) lowers the augmented Lagrangian; a short run keeps
    every design margin >= 0 and records every step; a run stopped after 3 steps and resumed
    from its checkpoint ends with the same design, history and multipliers, bit for bit."""
    problem, u0, m0 = small_problem()
    settings = Settings(outer=2, inner_steps=2)
    eps = float(m0.smooth_max_correction)
    through = optimize(problem, u0, eps, settings, progress=False)
    h = through.history
    assert len(h) == 4 and all(r["converged"] and not r["rejected"] for r in h)
    assert h[1]["value"] < h[0]["value"]
    for key in ("objective", "constraints", "grad_norm", "result", "max_violation"):
        assert all(key in r for r in h)
    margins = mech.design_margins(problem.parametrization.to_design(through.last_u))
    assert all(np.all(np.asarray(v) >= 0) for v in margins.values())
    assert through.evaluations >= len(h)
    stem = tmp_path / "run"
    first = optimize(problem, u0, eps, settings, checkpoint=stem, checkpoint_every=1,
                     stop_after=3, progress=False)
    assert len(first.history) == 3 and stem.with_suffix(".npz").exists()
    resumed = optimize(problem, u0, eps, settings, checkpoint=stem, checkpoint_every=1,
                       resume=True, progress=False)
    assert np.array_equal(resumed.last_u, through.last_u)
    assert np.array_equal(resumed.u, through.u)
    assert [r["value"] for r in resumed.history] == [r["value"] for r in through.history]
    assert np.array_equal(resumed.multipliers, through.multipliers)


@pytest.mark.slow
@pytest.mark.heavy
def test_a_new_eps_or_method_compiles_nothing():
    # Compile once: after one run of each method, runs at another eps (a sweep's next point) and
    # from another start trace and compile no program (JAX's compile events, counted).
    problem, u0, m0 = small_problem()
    eps = float(m0.smooth_max_correction)
    for method in ("lbfgs", "adam"):
        optimize(problem, u0, eps, Settings(method=method, outer=1, inner_steps=1),
                 progress=False)
    events = []

    def listen(event, seconds, **kwargs):
        if event.startswith("/jax/core/compile/"):
            events.append(event)

    jax.monitoring.register_event_duration_secs_listener(listen)
    try:
        for method in ("lbfgs", "adam"):
            run = optimize(problem, u0 + 0.01, 0.8 * eps,
                           Settings(method=method, outer=1, inner_steps=2), progress=False)
            assert run.evaluations >= 2
    finally:
        jax.monitoring.unregister_event_duration_listener(listen)
    assert events == []


@pytest.mark.slow
@pytest.mark.heavy
def test_a_failed_solve_mid_run_is_rejected_without_a_nan():
    """Trial designs beyond a plane in u report a failed solve (the `fault` hook). L-BFGS: the
    line search never accepts one, no design or memory entry is non-finite. Adam (fixed steps):
    it steps in, the step is undone (recorded as rejected with its result code), and it goes on
    from the last good design."""

    problem, u0, m0 = small_problem()
    eps = float(m0.smooth_max_correction)
    clean = optimize(problem, u0, eps, Settings(outer=1, inner_steps=2), progress=False)
    moved = clean.history[-1]
    direction = np.asarray(clean.last_u) - np.asarray(u0)
    wall = 0.3 * float(direction @ direction)      # between the start and the first steps' end
    faulty = problem.with_fault(lambda u: float((u - u0) @ direction) > wall)
    run = optimize(faulty, u0, eps, Settings(outer=1, inner_steps=3), progress=False)
    assert np.all(np.isfinite(run.last_u))
    assert float((run.last_u - u0) @ direction) <= wall
    memory = [optax.tree.get(run.state, name) for name in
              ("diff_params_memory", "diff_updates_memory", "weights_memory")]
    assert all(np.all(np.isfinite(np.asarray(a))) for a in memory)
    assert moved["converged"]
    adam = optimize(faulty, u0, eps, Settings(method="adam", outer=1, inner_steps=6,
                                               learning_rate=0.5), progress=False)
    rejected = [r for r in adam.history if r["rejected"]]
    assert rejected and all(np.isfinite(r["value"]) or r["result"] & 1 for r in rejected)
    assert np.all(np.isfinite(adam.last_u))
    assert float((adam.last_u - u0) @ direction) <= wall
    assert math.isfinite(adam.history[0]["value"])


@pytest.mark.slow
@pytest.mark.heavy
def test_baselines_run_on_the_shared_evaluator():
    """NSGA-II and CMA-ES (optional extra) run for a short budget on the same evaluator and
    return evaluations with objectives, constraints and times."""
    need_package("pymoo")
    need_package("cma")
    from optimize import baselines

    problem, u0, m0 = small_problem()
    nsga = baselines.nsga2(problem, budget_s=3.0, population=8, u0=u0)
    u, f, g, ok, t = nsga.arrays()
    assert len(u) >= 8 and f.shape == (len(u), 2) and np.all(np.diff(t) >= 0)
    np.testing.assert_allclose(u[0], u0, atol=1e-6)           # (b) seeded into the population
    assert ok[0] and f[0, 0] == pytest.approx(-1.0, rel=1e-9)
    eps = float(m0.smooth_max_correction)
    cma = baselines.cmaes(problem, eps, u0, budget_s=3.0)
    u, f, g, ok, t = cma.arrays()
    assert len(u) > 0 and f.shape == (len(u), 2) and len(g) == len(u) and np.all(np.diff(t) >= 0)
    # how many of its samples are feasible within 3 s depends on the machine's speed (11
    # samples, none feasible, in one loaded CI run): the best is the feasible one, where any is
    feasible = ok & np.all(g <= 0, axis=1) & (f[:, 1] <= eps)
    best = baselines.feasible_best(cma, eps)
    assert (best is None) == (not feasible.any())
    if best is not None:
        assert feasible[best] and f[best, 0] == f[feasible, 0].min()


def test_cmaes_writes_no_files(tmp_path, monkeypatch):
    """A CMA-ES run leaves its working directory empty (cma's loggers, on by default, write an
    `outcmaes/` folder there): on a stand-in problem of the same interface, a quadratic, fast."""
    need_package("cma")
    from types import SimpleNamespace

    from optimize import baselines

    class Quadratic:
        def evaluate(self, u, eps):
            m = SimpleNamespace(smooth_max_correction=1e-3 * float(np.sum(u**2)), converged=True)
            return float(np.sum((u - 1.0) ** 2)), np.array([u[0] - 0.5, 0.0]), m

    monkeypatch.chdir(tmp_path)
    record = baselines.cmaes(Quadratic(), 0.02, np.zeros(3), budget_s=0.2)
    assert len(record.u) > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == []
