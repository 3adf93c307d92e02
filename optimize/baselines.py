"""What users would pick instead of gradients: pymoo's NSGA-II and the `cma` package's CMA-ES.

Both see the same parameters, bounds and constraints as the gradient method, through the same
compiled evaluator (`optimizer.Problem.evaluate`: the loop estimator, values only; it vmaps over
rays and poses, and a population runs design after design through it). They search the box of
fractions x in [0, 1]^n, u = logit(x) (`parametrization.Parametrization`'s bounds), and stop
at a wall-time budget, compile time included. Optional extra: `pip install hexaflex[baselines]`.
"""

import dataclasses
import math
import time

import numpy as np

from .optimizer import Problem


FAILED = 1e3
"""Objective and constraint values given to an evaluation whose solves failed."""


def _u(x):
    x = np.clip(np.asarray(x, float), 1e-9, 1.0 - 1e-9)
    return np.log(x) - np.log1p(-x)


def fractions(u):
    """The box coordinates x = sigmoid(u) of parameters u."""
    return 1.0 / (1.0 + np.exp(-np.asarray(u, float)))


@dataclasses.dataclass
class Evaluated:
    """Every design a baseline evaluated, in order: parameters (n, size), objectives (n, 2) =
    (-workspace / scale, smooth max correction mm), constraints (n, m) without the eps one,
    whether its solves converged (n,), and the wall time at each evaluation, s (from the start)."""

    u: list = dataclasses.field(default_factory=list)
    objectives: list = dataclasses.field(default_factory=list)
    constraints: list = dataclasses.field(default_factory=list)
    converged: list = dataclasses.field(default_factory=list)
    seconds: list = dataclasses.field(default_factory=list)

    def arrays(self):
        """(u, objectives, constraints, converged, seconds) as numpy arrays (see the class)."""
        return (np.asarray(self.u), np.asarray(self.objectives), np.asarray(self.constraints),
                np.asarray(self.converged, bool), np.asarray(self.seconds))


def _evaluator(problem: Problem, record: Evaluated, t0):
    def evaluate(u):
        f, g, m = problem.evaluate(u, math.inf)
        f, g, c = float(f), np.asarray(g)[:-1], float(m.smooth_max_correction)
        ok = bool(m.converged) and np.isfinite(f) and np.all(np.isfinite(g)) and np.isfinite(c)
        objectives = np.array([f, c]) if ok else np.full(2, FAILED)
        constraints = g if ok else np.full(g.shape, FAILED)
        record.u.append(np.asarray(u, float))
        record.objectives.append(objectives)
        record.constraints.append(constraints)
        record.converged.append(ok)
        record.seconds.append(time.perf_counter() - t0)
        return objectives, constraints

    return evaluate


def nsga2(problem: Problem, budget_s: float, population: int = 24, seed: int = 1,
          u0=None) -> Evaluated:
    """pymoo's NSGA-II on (-workspace, smooth max correction) under the constraints, for
    `budget_s` seconds of wall time (the generation under way when it runs out finishes).
    `u0` (optional) is put into the first population."""
    from pymoo.algorithms.moo.nsga2 import NSGA2
    from pymoo.core.evaluator import Evaluator
    from pymoo.core.problem import Problem as PymooProblem
    from pymoo.problems.static import StaticProblem

    t0 = time.perf_counter()
    record = Evaluated()
    evaluate = _evaluator(problem, record, t0)
    size = problem.parametrization.size
    n_con = len(problem.constraint_names) - 1
    box = PymooProblem(n_var=size, n_obj=2, n_ieq_constr=n_con, xl=np.zeros(size),
                       xu=np.ones(size))
    sampling = None
    if u0 is not None:
        rng = np.random.default_rng(seed)
        start = rng.uniform(0, 1, (population, size))
        start[0] = fractions(u0)
        sampling = start
    algorithm = NSGA2(pop_size=population, **({"sampling": sampling} if sampling is not None
                                              else {}))
    algorithm.setup(box, termination=("n_gen", 10**9), seed=seed, verbose=False)
    while time.perf_counter() - t0 < budget_s:
        pop = algorithm.ask()
        out = [evaluate(_u(x)) for x in pop.get("X")]
        static = StaticProblem(box, F=np.array([o[0] for o in out]),
                               G=np.array([o[1] for o in out]))
        Evaluator().eval(static, pop)
        algorithm.tell(infills=pop)
    return record


def cmaes(problem: Problem, eps: float, u0, budget_s: float, target=None, sigma0: float = 0.2,
          seed: int = 1) -> Evaluated:
    """CMA-ES (`cma`, with its augmented-Lagrangian constraint handling `ConstrainedFitnessAL`)
    on the epsilon-constrained scalar problem: minimise -workspace / scale subject to the
    constraints and smooth max correction <= eps (mm), from u0, until `budget_s` seconds or
    until a feasible design reaches `target` (an objective value)."""
    import cma

    t0 = time.perf_counter()
    record = Evaluated()
    evaluate = _evaluator(problem, record, t0)
    cache = {}

    def both(x):
        key = np.asarray(x, float).tobytes()
        if key not in cache:
            (f, c), g = evaluate(_u(x))
            cache.clear()
            cache[key] = (f, np.concatenate([g, [c / eps - 1.0 if c < FAILED else FAILED]]))
        return cache[key]

    # no files: cma's loggers would write an `outcmaes/` folder into the working directory. The
    # constraint handler makes its loggers (and that folder) when it is built, whatever its
    # `logging`: it is built here, with cma's dummy logger (the switch its module names).
    x0 = fractions(u0)
    fitness = cma.ConstrainedFitnessAL(lambda x: both(x)[0], lambda x: list(both(x)[1]),
                                       dimension=len(x0), find_feasible_first=True, logging=0)
    handler = cma.constraints_handler
    saved, handler._Logger = handler._Logger, cma.logger.LoggerDummy
    try:
        fitness.al  # noqa: B018 (builds the augmented Lagrangian now)
    finally:
        handler._Logger = saved
    es = cma.CMAEvolutionStrategy(x0, sigma0, {
        "seed": seed, "verbose": -9, "verb_log": 0, "verb_disp": 0, "bounds": [0.0, 1.0],
        "tolfun": 0, "tolx": 1e-12})
    best = math.inf
    while time.perf_counter() - t0 < budget_s and not es.stop():
        xs = es.ask()
        es.tell(xs, [fitness(x) for x in xs])
        fitness.update(es)
        for (f, c), g in zip(record.objectives[-len(xs):], record.constraints[-len(xs):],
                             strict=True):
            if c <= eps and np.all(g <= 0) and f < best:
                best = f
        if target is not None and best <= target:
            break
    return record


def feasible_best(record: Evaluated, eps=math.inf):
    """Index of the best (least objective) evaluation whose constraints hold (and correction <=
    eps), or None."""
    u, f, g, ok, _ = record.arrays()
    if not len(u):
        return None
    good = ok & np.all(g <= 0, axis=1) & (f[:, 1] <= eps)
    if not np.any(good):
        return None
    return int(np.flatnonzero(good)[np.argmin(f[good, 0])])


def time_to_reach(record: Evaluated, target: float, eps=math.inf):
    """Wall time (s) at which a feasible evaluation first reached `target`, or None."""
    u, f, g, ok, t = record.arrays()
    if not len(u):
        return None
    good = ok & np.all(g <= 0, axis=1) & (f[:, 1] <= eps) & (f[:, 0] <= target)
    return float(t[np.flatnonzero(good)[0]]) if np.any(good) else None
