"""Constrained design optimisation: an augmented Lagrangian around optax L-BFGS or Adam.

The problem (`Problem`): maximise the stress-limited workspace of `parametrization.to_design(u)`
subject to `objectives.constraints` <= 0 and, for the epsilon-constraint sweep (`pareto`), the
smooth maximum correction <= eps. The objective is -workspace / (b)'s workspace; eps is an
argument of the compiled step, so a sweep compiles once.

Constraints enter through the Powell-Hestenes-Rockafellar augmented Lagrangian
    L(u; lam, mu) = f(u) + sum_i (max(0, lam_i + mu (g_i(u) + margin))^2 - lam_i^2) / (2 mu),
plus a quadratic penalty on |u| above `U_CAP` (the parametrisation's sigmoid is flat near
its bounds), minimised over u by `inner_steps` steps of optax (L-BFGS with its zoom line
search, or Adam) in one jitted update per step, then lam_i <- max(0, lam_i + mu (g_i +
margin)) and mu grows tenfold (to `mu_max`) while the largest violation falls by less than a
quarter. Penalties alone would end infeasible by an amount that shrinks only as mu grows; the
multipliers converge to the KKT ones with a bounded mu.
The run returns the best design whose loop-estimator constraints all hold (`Run.feasible`),
among every design it measured (each step's start and each outer iteration's end).

A trial design on which a compliant solve fails has L = inf and a zero gradient: the line search
rejects it. A step whose start, update or accepted point is not finite is undone (the last
finite design again, the optimiser state fresh, so the L-BFGS memory never holds a non-finite
pair); the history records it (`rejected`) with the solvers' result bits.

Checkpoints (`checkpoint_every`): the whole state (design, optimiser state, multipliers, step
counters, history) as `<path>.npz` plus `<path>.json`, each written to a temporary file and
renamed; `resume=True` continues from them and ends with the same design, bit for bit.
"""

import dataclasses
import json
import math
import os
import pathlib
import tempfile
import time
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np
import optax

from mechanism import batching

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
    """

    parametrization: Parametrization
    limits: Limits
    workspace_scale: float
    estimator: Estimator = objectives.LOOP
    fault: Callable | None = None

    def __post_init__(self):
        self._compiled = {}

    def with_fault(self, fault) -> "Problem":
        """A copy with the `fault` hook, sharing this problem's compiled programs."""
        twin = dataclasses.replace(self, fault=fault)
        twin._compiled = self._compiled
        return twin

    def terms(self, u, eps):
        """(objective f, constraints g (incl. the eps one last), measures) at u (traceable)."""
        m = objectives.measures(self.parametrization.to_design(u), self.estimator)
        g = jnp.concatenate([objectives.constraints(m, self.limits),
                             jnp.reshape(m.smooth_max_correction / eps - 1.0, (1,))])
        return -m.workspace / self.workspace_scale, g, m

    @property
    def constraint_names(self) -> list:
        return (list(objectives.CONSTRAINTS) + objectives.margin_names(self.parametrization.base)
                + (["micro_stroke"] if self.estimator.micro else []) + ["correction_eps"])

    def _faulty(self, u):
        return self.fault is not None and bool(self.fault(np.asarray(u)))

    def _failed(self, m):
        return m._replace(converged=np.False_, result=np.asarray(m.result) | 1)

    def evaluate(self, u, eps):
        """(f, g, measures) compiled, values only (the loop's multiplier updates, the baselines'
        evaluations)."""
        if "evaluate" not in self._compiled:
            self._compiled["evaluate"] = jax.jit(self.terms)
        f, g, m = self._compiled["evaluate"](np.asarray(u, np.float64), np.asarray(eps, np.float64))
        if self._faulty(u):
            return np.float64(np.inf), g, self._failed(m)
        return f, g, m

    def objective(self, u, lam, mu, eps, margin):
        """The augmented Lagrangian at u (module docstring): (value, gradient, (f, g,
        measures)), compiled once; value inf and gradient zero where a solve failed."""
        if "program" not in self._compiled:
            self._compiled["program"] = _objective_program(self)
        value, grad, (f, g, m) = self._compiled["program"](*_host(u, lam, mu, eps, margin))
        if self._faulty(u):
            return np.float64(np.inf), np.zeros_like(grad), (f, g, self._failed(m))
        return value, grad, (f, g, m)


U_CAP = 4.0
"""|u| beyond which `_augmented` adds a quadratic penalty: the sigmoid of the parametrisation
is flat near its bounds (slope 3e-4 of its peak at |u| = 8, where runs without it drifted and
stuck: a quantity at a bound could not come back), and at |u| = 4 a quantity is within 1.8 % of
its range from a bound with a slope 1/14 of the peak."""


def _augmented(problem: Problem, u, lam, mu, eps, margin):
    f, g, m = problem.terms(u, eps)
    psi = (jnp.maximum(0.0, lam + mu * (g + margin)) ** 2 - lam**2) / (2.0 * mu)
    value = f + jnp.sum(psi) + jnp.sum(jnp.maximum(0.0, jnp.abs(u) - U_CAP) ** 2)
    ok = m.converged & jnp.isfinite(value)
    return jnp.where(ok, value, jnp.inf), (f, g, m)


def _finite(tree):
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree_util.tree_leaves(tree)
                              if jnp.issubdtype(a.dtype, jnp.floating)]))


def make_optimizer(method: str, learning_rate: float = 0.05, memory_size: int = 10):
    """optax L-BFGS (zoom line search, 20 steps at most) or Adam."""
    if method == "lbfgs":
        return optax.lbfgs(memory_size=memory_size, linesearch=optax.scale_by_zoom_linesearch(
            max_linesearch_steps=20, initial_guess_strategy="one"))
    if method == "adam":
        return optax.adam(learning_rate)
    raise ValueError(f"method must be 'lbfgs' or 'adam', got {method!r}")


def _objective_program(problem: Problem):
    """The augmented Lagrangian's value, gradient and terms at u, compiled once per problem."""
    def program(u, lam, mu, eps, margin):
        (value, (f, g, m)), grad = jax.value_and_grad(
            lambda x: _augmented(problem, x, lam, mu, eps, margin), has_aux=True)(u)
        ok = jnp.isfinite(value) & jnp.all(jnp.isfinite(grad))
        return jnp.where(ok, value, jnp.inf), jnp.where(ok, grad, 0.0), (f, g, m)

    return jax.jit(program)


def _host_value_fn(objective, lam, mu, eps, margin):
    """value_fn(u) for optax's line search: its value and gradient computed by `program` (its own
    compiled executable, called back from the update's), so that the update's program holds
    optax's arithmetic only and compiles in a second, not a copy of the objective's."""
    shapes = (jax.ShapeDtypeStruct((), jnp.float64), None)

    def call(u):
        out = (shapes[0], jax.ShapeDtypeStruct(u.shape, jnp.float64))
        return jax.pure_callback(
            lambda *a: tuple(np.asarray(y) for y in objective(*a)[:2]), out,
            u, lam, mu, eps, margin)

    @jax.custom_vjp
    def value_fn(u):
        return call(u)[0]

    def forward(u):
        value, grad = call(u)
        return value, grad

    def backward(grad, cotangent):
        return (cotangent * grad,)

    value_fn.defvjp(forward, backward)
    return value_fn


def _update_function(objective, method: str, opt):
    """One optimiser update, jitted: (grad, value) at u -> the next u and state, or the last
    finite design again with a fresh state where anything is not finite."""
    def update(u, state, u_good, value, grad, lam, mu, eps, margin):
        start_ok = jnp.isfinite(value) & _finite(grad)
        grad = jnp.where(start_ok, grad, 0.0)
        if method == "lbfgs":
            value_fn = _host_value_fn(objective, lam, mu, eps, margin)
            updates, new_state = opt.update(grad, state, u, value=value, grad=grad,
                                            value_fn=value_fn)
            accepted_ok = jnp.isfinite(optax.tree.get(new_state, "value"))
        else:
            updates, new_state = opt.update(grad, state, u)
            accepted_ok = True
        u_new = u + updates
        good = start_ok & _finite(updates) & _finite(new_state) & accepted_ok
        back = jnp.where(start_ok, u, u_good)              # where the next step starts if not good
        fresh = opt.init(back)
        out_state = jax.tree_util.tree_map(lambda a, b: jnp.where(good, a, b), new_state, fresh)
        return jnp.where(good, u_new, back), out_state, back, ~good

    return jax.jit(update)


def _host(*arrays):
    """numpy copies: the compiled objective places its inputs on its own device mesh."""
    return tuple(np.asarray(a) for a in arrays)


def _driver_put(method, *arrays):
    """The arrays on the device that runs the optimiser's update (see
    `mechanism.batching.RESERVED_ENV`): the reserved one, or the only one."""
    device = batching.driver_device()
    if device is None:
        if method == "lbfgs" and batching.device_mesh().size > 1:
            raise RuntimeError(
                "the L-BFGS update calls the objective back from its own program, which then "
                "holds a device the solves are split over: reserve one device for it "
                f"({batching.RESERVED_ENV}=1 and XLA_FLAGS=--xla_force_host_platform_device_"
                "count=<cores + 1>, as experiments.optimize_layout sets), or run on one device")
        device = jax.devices()[0]
    return tuple(jax.device_put(a, device) for a in arrays)


def _step(problem, method, opt, carry, lam, mu, eps, margin):
    """One step: the objective at u (value, gradient, terms for the history), then the update."""
    key = ("update", method, id(opt))
    if key not in problem._compiled:
        # the update calls back whichever problem is current (a `with_fault` copy shares it)
        problem._compiled[key] = _update_function(
            lambda *a: problem._compiled["current"].objective(*a), method, opt)
    problem._compiled["current"] = problem
    update = problem._compiled[key]
    u, state, u_good = carry
    mu = np.float64(mu)
    margin = np.float64(margin)
    value, grad, (f, g, m) = problem.objective(u, lam, mu, eps, margin)
    u, state, u_good, rejected = update(u, state, u_good,
                                        *_driver_put(method, value, grad, lam, mu, eps, margin))
    record = {"value": value, "objective": f, "constraints": g, "max_violation": jnp.max(g),
              "grad_norm": jnp.linalg.norm(grad), "converged": m.converged, "result": m.result,
              "rejected": rejected, "workspace_mm3": m.workspace,
              "smooth_max_correction_mm": m.smooth_max_correction,
              "max_hinge_stress_MPa": m.max_hinge_stress}
    return (u, state, u_good), record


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
        history: One dict per step (see `_step_function`'s record), plus "outer" and "step".
        evaluations: Objective evaluations (each with its gradient) used, line search included.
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


def save_checkpoint(path, carry, lam, mu, counters, history, best):
    """Writes a run's state to `path` (.npz arrays beside a .json of the rest), bit for bit."""
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    u, state, u_good = carry
    leaves = jax.tree_util.tree_leaves(state)
    arrays = {"u": np.asarray(u), "u_good": np.asarray(u_good), "lam": np.asarray(lam),
              "best_u": np.asarray(best[0]) if best[0] is not None else np.zeros(0),
              **{f"state_{i}": np.asarray(a) for i, a in enumerate(leaves)}}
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
    key = ("optimizer", settings.method, settings.learning_rate)
    if key not in problem._compiled:
        problem._compiled[key] = make_optimizer(settings.method, settings.learning_rate)
    opt = problem._compiled[key]
    (u0,) = _driver_put(settings.method, jnp.asarray(u0, jnp.float64))
    n_con = len(problem.constraint_names)
    carry = (u0, opt.init(u0), u0)
    lam, mu, history, best = np.zeros(n_con), settings.mu, [], (None, None)
    counters = [0, 0, math.inf]                   # outer, inner step, last outer violation
    if resume and checkpoint is not None and pathlib.Path(checkpoint).with_suffix(".json").exists():
        carry, lam, mu, counters, history, best = load_checkpoint(checkpoint, carry[1])
        carry = jax.tree_util.tree_map(lambda a: _driver_put(settings.method, a)[0], carry)
    eps = np.float64(eps)
    last_state = carry[1]
    bar = _progress(settings.outer * settings.inner_steps, len(history), progress, label)
    while counters[0] < settings.outer:
        while counters[1] < settings.inner_steps:
            if stop_after is not None and len(history) >= stop_after:
                if checkpoint is not None:
                    save_checkpoint(checkpoint, carry, lam, mu, counters, history, best)
                bar.close()
                return _finish(carry, best, history, t0, lam, last_state)
            start = np.asarray(carry[0])
            carry, record = _step(problem, settings.method, opt, carry, lam, mu, eps,
                                  settings.margin)
            last_state = carry[1]
            record = _to_host(record)
            if (record["converged"] and record["max_violation"] <= settings.feasibility_tol
                    and (best[0] is None or record["objective"] < best[1])):
                best = (start, record["objective"])    # the step's start, where it was measured
            record.update(outer=counters[0], step=len(history), mu=mu,
                          seconds=time.perf_counter() - t0,
                          evaluations=1 + _linesearch_count(carry[1], settings.method))
            history.append(record)
            counters[1] += 1
            bar.update(1)
            bar.set_postfix(objective=f"{record['objective']:.4g}",
                            violation=f"{record['max_violation']:.2e}")
            if checkpoint is not None and checkpoint_every and len(history) % checkpoint_every == 0:
                save_checkpoint(checkpoint, carry, lam, mu, counters, history, best)
        f, g, m = problem.evaluate(carry[0], eps)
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
        carry = (u, opt.init(u), u_good)           # new multipliers: a fresh memory
    bar.close()
    if checkpoint is not None:
        save_checkpoint(checkpoint, carry, lam, mu, counters, history, best)
    return _finish(carry, best, history, t0, lam, last_state)


def _linesearch_count(state, method):
    """Evaluations (value and gradient) of the last step's zoom line search."""
    if method != "lbfgs":
        return 0
    return int(optax.tree.get(state, "num_linesearch_steps"))


def _progress(total, done, enabled, label):
    try:
        from tqdm.auto import tqdm
    except ImportError:  # tqdm is optional: no bar
        enabled = False
    if not enabled:
        class _Silent:
            def update(self, n):
                pass

            def set_postfix(self, **kw):
                pass

            def close(self):
                pass

        return _Silent()
    return tqdm(total=total, initial=done, desc=label, leave=False)


def _finish(carry, best, history, t0, lam, state):
    last = np.asarray(carry[0])
    feasible = best[0] is not None
    u = best[0] if feasible else last
    objective = best[1] if feasible else (history[-1]["objective"] if history else math.nan)
    evaluations = sum(r["evaluations"] for r in history)
    return Run(np.asarray(u), feasible, objective, history, evaluations,
               time.perf_counter() - t0, last, np.asarray(lam), state)
