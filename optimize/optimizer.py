"""Constrained design optimisation: an augmented Lagrangian around optax L-BFGS or Adam.

The problem (`Problem`): maximise the stress-limited workspace of `parametrization.to_design(u)`
subject to `objectives.constraints` <= 0 and, for the epsilon-constraint sweep (`pareto`), the
smooth maximum correction <= eps. The objective is -workspace / (b)'s workspace; eps is an
argument of the compiled step, so a sweep compiles once.

Constraints enter through the Powell-Hestenes-Rockafellar augmented Lagrangian
    L(u; lam, mu) = f(u) + sum_i (max(0, lam_i + mu (g_i(u) + margin))^2 - lam_i^2) / (2 mu),
plus a quadratic penalty on |u| above `U_CAP` (the parametrisation's sigmoid is flat near
its bounds), minimised over u by `inner_steps` steps of L-BFGS (optax's `scale_by_lbfgs`
direction, a weak Wolfe `line_search`) or Adam, then lam_i <- max(0, lam_i + mu (g_i +
margin)) and mu grows tenfold (to `mu_max`) while the largest violation falls by less than a
quarter. Penalties alone would end infeasible by an amount that shrinks only as mu grows; the
multipliers converge to the KKT ones with a bounded mu.
The run returns the best design whose loop-estimator constraints all hold (`Run.feasible`),
among every design it measured (each step's start and each outer iteration's end).

The loop runs on the host: each evaluation is one call of the problem's compiled value-and-
gradient program (whose solves split over every device, `mechanism.core.batching`), each update one
call of optax's small jitted update, and the line search is Python between them. No program
calls another back, so a process with any number of devices runs it.

A trial design on which a compliant solve fails has L = inf and a zero gradient: the line search
takes it for too long a step. A step whose start or update is not finite, or whose line search
finds no decrease, is undone (the last finite design again, the optimiser state fresh, so the
L-BFGS memory never holds a non-finite pair); the history records it (`rejected`) with the
solvers' result bits.

Checkpoints (`checkpoint_every`): the whole state (design, optimiser state, multipliers, step
counters, history) as `<path>.npz` plus `<path>.json`, each written to a temporary file and
renamed; `resume=True` continues from them and ends with the same design, bit for bit.

Why optax's direction and not scipy's L-BFGS-B (`jac=True`), measured on one inner problem from
(b) (lam = 0, mu = 10, eps = (b)'s correction, 8 iterations, 2 CPU cores): scipy went further on
the clean problem (L from -1.00 to -3.58 in 14 evaluations, against -3.38 in 12), but with a
wall past which every solve fails (L = inf) it stopped at the start after 3 evaluations
("relative reduction of f"), where this loop reached -1.13 (112 evaluations, 4 steps rejected).
Its state also lives inside its Fortran loop, so a run could not be checkpointed and resumed bit
for bit. The box it handles natively is not needed: the parametrisation is unconstrained.
"""

import dataclasses
import functools
import json
import math
import os
import pathlib
import tempfile
import time
import typing
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mechanism.core import batching
from mechanism.core.progress import progress_bar

from . import objectives
from .objectives import Estimator, Limits
from .parametrization import Parametrization


@dataclasses.dataclass(eq=False)
class Problem:
    """What is optimised (compared by identity: its compiled functions are built once, and
    shared by the copies `with_fault` makes).

    Attributes:
        parametrization: u <-> designs.
        limits: The constraints' reference values (`objectives.reference_limits`).
        workspace_scale: The objective's unit, mm^3 (structure (b)'s loop-estimator workspace).
        estimator: The loop's estimator sizes.
        fault: Test hook, fault(u: numpy array) -> bool, applied to each evaluation's result
            outside the compiled program: where True the evaluation reports what a failed solve
            reports (not converged, MAX_ITERATIONS, objective inf, gradient zero), so that the
            loop's handling of a failure is checked without searching for a design that fails.
        active: The exchange method's active set (`estimator.active_poses` rows of region
            coordinates, `optimize.certification`): every evaluation checks its poses;
            `optimize` updates it after each outer iteration (`exchange`). Home where None.
    """

    parametrization: Parametrization
    limits: Limits
    workspace_scale: float
    estimator: Estimator = objectives.LOOP
    fault: Callable | None = None
    active: np.ndarray | None = None

    def __post_init__(self):
        self._programs = {"evaluate": batching.jit(self.terms), "objective": _objective_program(self)}
        self.exchange_s = 0.0                      # wall time spent in `exchange`, s
        if self.estimator.active_poses and self.active is None:
            self.active = objectives.home_coordinates(self.estimator.active_poses)

    def with_fault(self, fault) -> "Problem":
        """A copy with the `fault` hook, sharing this problem's compiled programs."""
        twin = dataclasses.replace(self, fault=fault)
        twin._programs = self._programs
        return twin

    def terms(self, u, eps, active=None):
        """(objective f, constraints g (incl. the eps one last), measures) at u (traceable)."""
        design = self.parametrization.to_design(u)
        m = objectives.measures(design, self.estimator, active=active)
        g = jnp.concatenate([objectives.constraints(m, self.limits, self.estimator.gaps,
                                                    objectives.strut_allowable(design)),
                             jnp.reshape(m.smooth_max_correction / eps - 1.0, (1,))])
        return -m.workspace / self.workspace_scale, g, m

    def exchange(self, u):
        """The exchange step at u: the active set updated for its design
        (`certification.exchange`); nothing without active slots."""
        if self.estimator.active_poses:
            from .certification import exchange

            t0 = time.perf_counter()
            self.active = exchange(self.parametrization.to_design(np.asarray(u, np.float64)),
                                   self.limits, self.estimator, self.active)
            self.exchange_s += time.perf_counter() - t0

    @property
    def constraint_names(self) -> list:
        return objectives.constraint_names(self.parametrization.base, self.estimator) \
            + ["correction_eps"]

    def _faulty(self, u):
        return self.fault is not None and bool(self.fault(np.asarray(u)))

    def _failed(self, m):
        return m._replace(converged=np.False_, result=np.asarray(m.result) | 1)

    def evaluate(self, u, eps):
        """(f, g, measures) compiled, values only (the loop's multiplier updates, the baselines'
        evaluations)."""
        f, g, m = self._programs["evaluate"](np.asarray(u, np.float64), np.asarray(eps, np.float64),
                                             self.active)
        if self._faulty(u):
            return np.float64(np.inf), g, self._failed(m)
        return f, g, m

    def objective(self, u, lam, mu, eps, margin):
        """The augmented Lagrangian at u (module docstring): (value, gradient, (f, g,
        measures)), compiled once, called from the host (any number of devices); value inf and
        gradient zero where a solve failed."""
        value, grad, (f, g, m) = self._programs["objective"](
            *(np.asarray(a, np.float64) for a in (u, lam, mu, eps, margin)), self.active)
        if self._faulty(u):
            return np.float64(np.inf), np.zeros(np.shape(grad)), (f, g, self._failed(m))
        return np.float64(value), np.asarray(grad), (f, g, m)


U_CAP = 4.0
"""|u| beyond which `_augmented` adds a quadratic penalty: the sigmoid of the parametrisation
is flat near its bounds (slope 3e-4 of its peak at |u| = 8, where runs without it drifted and
stuck: a quantity at a bound could not come back), and at |u| = 4 a quantity is within 1.8 % of
its range from a bound with a slope 1/14 of the peak."""


def _augmented(problem: Problem, u, lam, mu, eps, margin, active=None):
    f, g, m = problem.terms(u, eps, active)
    psi = (jnp.maximum(0.0, lam + mu * (g + margin)) ** 2 - lam**2) / (2.0 * mu)
    value = f + jnp.sum(psi) + jnp.sum(jnp.maximum(0.0, jnp.abs(u) - U_CAP) ** 2)
    ok = m.converged & jnp.isfinite(value)
    return jnp.where(ok, value, jnp.inf), (f, g, m)


def make_optimizer(method: str, learning_rate: float = 0.05, memory_size: int = 10):
    """optax's L-BFGS direction (`scale_by_lbfgs`: its step length comes from `line_search`,
    on the host) or Adam (fixed steps of `learning_rate`, in u)."""
    if method == "lbfgs":
        return optax.scale_by_lbfgs(memory_size)
    if method == "adam":
        return optax.adam(learning_rate)
    raise ValueError(f"method must be 'lbfgs' or 'adam', got {method!r}")


@functools.cache
def _optimizer(method: str, learning_rate: float):
    """(init, update) of `make_optimizer`'s transformation, jitted: a small program of optax's
    arithmetic alone, shared by every problem."""
    opt = make_optimizer(method, learning_rate)
    return batching.jit(opt.init), batching.jit(opt.update)


def _objective_program(problem: Problem):
    """The augmented Lagrangian's value, gradient and terms at u, compiled once per problem."""
    def program(u, lam, mu, eps, margin, active):
        (value, (f, g, m)), grad = jax.value_and_grad(
            lambda x: _augmented(problem, x, lam, mu, eps, margin, active), has_aux=True)(u)
        ok = jnp.isfinite(value) & jnp.all(jnp.isfinite(grad))
        return jnp.where(ok, value, jnp.inf), jnp.where(ok, grad, 0.0), (f, g, m)

    return batching.jit(program)


class Point(typing.NamedTuple):
    """A design the loop evaluated: u, the augmented Lagrangian's value and gradient there (inf
    and zero where a solve failed), and its terms (f, g, measures)."""

    u: np.ndarray
    value: float
    grad: np.ndarray
    terms: tuple

    @property
    def finite(self) -> bool:
        return bool(np.isfinite(self.value) and np.all(np.isfinite(self.grad)))


ARMIJO = 1e-4
"""Sufficient decrease of `line_search`: value <= value0 + ARMIJO t slope0."""
CURVATURE = 0.9
"""Weak Wolfe curvature of `line_search`: slope(t) >= CURVATURE slope0, which keeps every pair
the L-BFGS memory stores of positive curvature (the usual 0.9 for quasi-Newton directions;
Nocedal and Wright, Numerical Optimization, 2006, sec. 3.1)."""
LINE_SEARCH_STEPS = 20
"""Evaluations `line_search` spends at most on one step."""


def line_search(evaluate, start: Point, direction, max_steps: int = LINE_SEARCH_STEPS):
    """A weak Wolfe step along u - t direction by bisection and doubling from t = 1 (Lewis and
    Overton, "Nonsmooth optimization via quasi-Newton methods", Math. Program. 2013, sec. 4.2;
    an L-BFGS direction is scaled so that t = 1 is usually accepted at once). A trial whose
    value is not finite (a failed solve) counts as too long a step.

    Args:
        evaluate: u -> Point.
        start: The evaluated start (finite, with grad . direction > 0).
        direction: The step's direction (u moves along minus it).
        max_steps: Evaluations at most.

    Returns:
        (the accepted Point, or the last one of sufficient decrease where none met the curvature
        condition, or None where none decreased enough; evaluations spent).
    """
    slope = -float(np.dot(start.grad, direction))
    lo, hi, t, best = 0.0, math.inf, 1.0, None
    for k in range(1, max_steps + 1):
        trial = evaluate(start.u - t * direction)
        if not (trial.finite and trial.value <= start.value + ARMIJO * t * slope):
            hi = t
        elif -float(np.dot(trial.grad, direction)) < CURVATURE * slope:
            lo, best = t, trial
        else:
            return trial, k
        t = 0.5 * (lo + hi) if math.isfinite(hi) else 2.0 * lo
    return best, max_steps


def _lbfgs_step(evaluate, start: Point, state, method_programs):
    """An L-BFGS step from a finite start: (the next Point or None where the line search found
    no decrease, the next state, evaluations)."""
    init, update = method_programs
    direction, new_state = update(start.grad, state, start.u)
    direction = np.asarray(direction)
    if not (np.all(np.isfinite(direction)) and np.dot(start.grad, direction) > 0):
        direction, new_state = update(start.grad, init(start.u), start.u)   # memory dropped
        direction = np.asarray(direction)
    point, evaluations = line_search(evaluate, start, direction)
    if point is None:
        return None, init(start.u), evaluations
    if np.dot(point.u - start.u, point.grad - start.grad) <= 0.0:   # no curvature pair to keep
        new_state = init(point.u)
    return point, new_state, evaluations


def _adam_step(start: Point, state, method_programs):
    """An Adam step: (the next u, or None where the update is not finite; the next state)."""
    _, update = method_programs
    updates, new_state = update(start.grad, state, start.u)
    u = start.u + np.asarray(updates)
    ok = np.all(np.isfinite(u)) and all(
        np.all(np.isfinite(np.asarray(a))) for a in jax.tree_util.tree_leaves(new_state))
    return (u, new_state) if ok else (None, state)


def _record(point: Point, rejected: bool, evaluations: int) -> dict:
    """The history's entry of a step, measured at its start."""
    f, g, m = point.terms
    g = np.asarray(g)
    return _to_host({
        "value": point.value, "objective": f, "constraints": g, "max_violation": np.max(g),
        "grad_norm": np.linalg.norm(point.grad), "converged": m.converged, "result": m.result,
        "rejected": rejected, "workspace_mm3": m.workspace,
        "smooth_max_correction_mm": m.smooth_max_correction,
        "max_hinge_stress_MPa": m.max_hinge_stress, "evaluations": evaluations})


@dataclasses.dataclass
class Settings:
    """The loop's numbers.

    Attributes:
        method: "lbfgs" or "adam".
        outer: Multiplier updates (outer iterations).
        inner_steps: Optimiser steps per outer iteration.
        mu: Initial penalty weight (dimensionless: the constraints are normalised).
        mu_max: Largest penalty weight.
        feasibility_tol: A design counts as feasible where every constraint is <= this.
        margin: The loop aims at every constraint <= -margin (the augmented Lagrangian is
            built on g + margin), so that its last iterates, which approach the boundary from
            outside by a few 1e-3, count as feasible (g <= feasibility_tol).
        learning_rate: Adam's step size (in u, whose unit is a logit).
    """

    method: str = "lbfgs"
    outer: int = 4
    inner_steps: int = 8
    mu: float = 10.0
    mu_max: float = 1e4
    feasibility_tol: float = 0.0
    margin: float = 0.005
    learning_rate: float = 0.05


@dataclasses.dataclass
class Run:
    """The result of `optimize`.

    Attributes:
        u: The best feasible design's parameters (the last design's where none was feasible).
        feasible: Whether `u` satisfies every loop constraint.
        objective: f at u (-workspace / scale).
        history: One dict per step (`_record`: measured at the step's start), plus "outer",
            "step", "mu" and "seconds".
        evaluations: Objective evaluations (each with its gradient) used, line search included
            (each record's "evaluations": those of its step).
        wall_s: Wall time, s (compile included).
        last_u: The last design's parameters.
        multipliers: The final lam.
        state: The optimiser's state after the last step (the L-BFGS memory).
    """

    u: np.ndarray
    feasible: bool
    objective: float
    history: list
    evaluations: int
    wall_s: float
    last_u: np.ndarray
    multipliers: np.ndarray
    state: object = None


def _to_host(record):
    return {k: (np.asarray(v).tolist()) for k, v in record.items()}


def save_checkpoint(path, carry, lam, mu, counters, history, best, active=None):
    """Writes a run's state to `path` (.npz arrays beside a .json of the rest), bit for bit;
    `active`: the problem's active set (`Problem.active`, read back by `load_active`)."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    u, state, u_good = carry
    leaves = jax.tree_util.tree_leaves(state)
    arrays = {"u": np.asarray(u), "u_good": np.asarray(u_good), "lam": np.asarray(lam),
              "best_u": np.asarray(best[0]) if best[0] is not None else np.zeros(0),
              **{f"state_{i}": np.asarray(a) for i, a in enumerate(leaves)},
              **({} if active is None else {"active": np.asarray(active)})}
    meta = {"mu": mu, "counters": counters, "history": history, "best_f": best[1],
            "has_best": best[0] is not None, "state_leaves": len(leaves)}
    for suffix, write in ((".npz", lambda f: np.savez(f, **arrays)),
                          (".json", lambda f: f.write(json.dumps(meta).encode()))):
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            write(f)
        os.replace(tmp, path.with_suffix(suffix))


def load_checkpoint(path, state_template):
    """The state `save_checkpoint` wrote, shaped like `state_template` (the L-BFGS state)."""
    path = pathlib.Path(path)
    meta = json.loads(path.with_suffix(".json").read_text())
    with np.load(path.with_suffix(".npz")) as data:
        arrays = {k: data[k] for k in data.files}
    treedef = jax.tree_util.tree_structure(state_template)
    if treedef.num_leaves != meta["state_leaves"]:
        raise ValueError(f"checkpoint {path} holds another optimiser's state")
    template = jax.tree_util.tree_leaves(state_template)
    state = jax.tree_util.tree_unflatten(treedef, [
        jnp.asarray(arrays[f"state_{i}"], dtype=t.dtype) for i, t in enumerate(template)])
    carry = (jnp.asarray(arrays["u"]), state, jnp.asarray(arrays["u_good"]))
    best = (arrays["best_u"] if meta["has_best"] else None, meta["best_f"])
    counters = [*meta["counters"][:2], float(meta["counters"][2])]
    return carry, arrays["lam"], meta["mu"], counters, meta["history"], best


def load_active(path):
    """The active set a checkpoint holds (`save_checkpoint`), or None."""
    with np.load(pathlib.Path(path).with_suffix(".npz")) as data:
        return np.array(data["active"]) if "active" in data.files else None


def optimize(problem: Problem, u0, eps=math.inf, settings: Settings | None = None, *,
             checkpoint=None, checkpoint_every: int = 0, resume: bool = False,
             stop_after=None, progress: bool = True, label: str = "optimise") -> Run:
    """Maximises the workspace subject to the constraints (and smooth max correction <= eps, mm),
    from u0, by the augmented Lagrangian (module docstring).

    Args:
        problem: The problem.
        u0: Starting parameters.
        eps: Bound on the smooth maximum correction, mm (inf: none).
        settings: The loop's numbers.
        checkpoint: Path stem of the checkpoint files (`.npz`, `.json`).
        checkpoint_every: Write a checkpoint every this many steps (0: never).
        resume: Continue from the checkpoint if it exists.
        stop_after: Stop after this many steps in all (a test's "killed" run), checkpoint first.
        progress: Show a tqdm bar (objective, largest violation).
        label: The bar's label.

    Returns:
        Run.
    """
    t0 = time.perf_counter()
    settings = settings or Settings()
    programs = _optimizer(settings.method, settings.learning_rate)
    init = programs[0]
    u0 = np.asarray(u0, np.float64)
    carry = (u0, init(u0), u0)
    lam, mu, history, best = np.zeros(len(problem.constraint_names)), settings.mu, [], (None, None)
    counters = [0, 0, math.inf]                   # outer, inner step, last outer violation
    if resume and checkpoint is not None and pathlib.Path(checkpoint).with_suffix(".json").exists():
        carry, lam, mu, counters, history, best = load_checkpoint(checkpoint, carry[1])
        saved = load_active(checkpoint)
        if saved is not None:
            problem.active = saved
    eps = np.float64(eps)
    point = None                                  # the evaluated design at carry's u, if any
    bar = progress_bar(None, progress, total=settings.outer * settings.inner_steps,
                       initial=len(history), desc=label, leave=False)
    while counters[0] < settings.outer:
        def evaluate(u, lam=lam, mu=mu):
            value, grad, terms = problem.objective(u, lam, mu, eps, settings.margin)
            return Point(np.asarray(u, np.float64), value, grad, terms)

        while counters[1] < settings.inner_steps:
            if stop_after is not None and len(history) >= stop_after:
                if checkpoint is not None:
                    save_checkpoint(checkpoint, carry, lam, mu, counters, history, best,
                                    problem.active)
                bar.close()
                return _finish(carry, best, history, t0, lam)
            point, carry, record = _step(evaluate, point, carry, settings.method, programs)
            start = record.pop("_u")
            if (record["converged"] and record["max_violation"] <= settings.feasibility_tol
                    and (best[0] is None or record["objective"] < best[1])):
                best = (start, record["objective"])    # the step's start, where it was measured
            record.update(outer=counters[0], step=len(history), mu=mu,
                          seconds=time.perf_counter() - t0)
            history.append(record)
            counters[1] += 1
            bar.update(1)
            bar.set_postfix(objective=f"{record['objective']:.4g}",
                            violation=f"{record['max_violation']:.2e}")
            if checkpoint is not None and checkpoint_every and len(history) % checkpoint_every == 0:
                save_checkpoint(checkpoint, carry, lam, mu, counters, history, best,
                                    problem.active)
        if problem.estimator.active_poses:
            problem.exchange(carry[0])             # the worst poses of the design reached
            point = None
        f, g, m = point.terms if point is not None else problem.evaluate(carry[0], eps)
        g = np.asarray(g)
        violation = float(np.max(g))
        if bool(m.converged) and violation <= settings.feasibility_tol and (
                best[0] is None or float(f) < best[1]):
            best = (np.asarray(carry[0]), float(f))
        lam = np.maximum(0.0, np.asarray(lam) + mu * (g + settings.margin))
        if violation > 0.25 * counters[2]:
            mu = min(10.0 * mu, settings.mu_max)
        counters = [counters[0] + 1, 0, max(violation, 0.0)]
        u, _, u_good = carry
        carry = (u, init(u), u_good)               # new multipliers: a fresh memory
        point = None                               # and a new value and gradient at u
    bar.close()
    if checkpoint is not None:
        save_checkpoint(checkpoint, carry, lam, mu, counters, history, best,
                                    problem.active)
    return _finish(carry, best, history, t0, lam)


def _step(evaluate, point, carry, method, programs):
    """One step from carry = (u, optimiser state, last finite u): the start evaluated (unless
    the last step's line search did), then the update. Returns (the evaluated point at the new
    u or None, the new carry, the history record measured at the start)."""
    u, state, u_good = carry
    evaluations = 0
    if point is None:
        point, evaluations = evaluate(u), 1
    init = programs[0]
    rejected = not point.finite
    if rejected:                                  # undone: the last finite design, state fresh
        nxt, carry = None, (u_good, init(u_good), u_good)
    elif method == "lbfgs":
        nxt, state, spent = _lbfgs_step(evaluate, point, state, programs)
        evaluations += spent
        rejected = nxt is None
        carry = (point.u if rejected else nxt.u, state, point.u)
        nxt = point if rejected else nxt
    else:
        u_new, state = _adam_step(point, state, programs)
        rejected = u_new is None
        carry = (point.u, init(point.u), point.u) if rejected else (u_new, state, point.u)
        nxt = None
    record = _record(point, rejected, evaluations)
    record["_u"] = point.u
    return nxt, carry, record


def _finish(carry, best, history, t0, lam):
    last = np.asarray(carry[0])
    feasible = best[0] is not None
    u = best[0] if feasible else last
    objective = best[1] if feasible else (history[-1]["objective"] if history else math.nan)
    evaluations = sum(r["evaluations"] for r in history)
    return Run(np.asarray(u), feasible, objective, history, evaluations,
               time.perf_counter() - t0, last, np.asarray(lam), carry[1])
