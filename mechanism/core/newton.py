"""The one Newton-Raphson driver of the toolkit, and its numerics (`SolverConfig`).

Every nonlinear solve (rigid forward kinematics, frames of beams, the mechanism's forward and
inverse solves) is this loop with its own residual, tangent, linear solve and retraction:

    residual(x) -> (r, aux)           the residual (any pytree) and what the tangent may reuse
    linearise(x, aux) -> factors      the tangent, factorised as the solve wants it
    solve(factors, r, aux) -> dx      the Newton step, K dx = -r (dense, or a condensation)
    retract(x, dx, lam) -> x'         x moved by lam dx (additive, or rotations by exp)

The loop owns the rest: a non-monotone backtracking line search, the tangent refresh policy, the
caps and the result code (`solution.Result`). The line search is a watchdog (Chamberlain, Powell,
Lemarechal and Pedersen, Math. Prog. Study 16, 1982; the non-monotone family of Grippo,
Lampariello and Lucidi, SIAM J. Numer. Anal. 23, 1986): up to `nonmonotone` full Newton steps
that raise the max-abs residual are accepted, since a slender beam's first step from a straight
state does (measured: 0.098 N to 188 N on the Mattiasson cantilever) before the next ones remove
it; every new lowest residual gives that allowance back. Once it is spent, steps are halved
while the residual does not fall below the current one. The allowance is the problem's default
where a config leaves it None: frames take it (`frame_solve.FRAME_NONMONOTONE`), the mechanism's
solves and rigid FK do not (measured: it changes none of their solves inside the workspace, and
outside it sends some to other, far-off equilibria). It
is one `lax.while_loop`, jit-compiled once and vmapped over poses and designs. It computes values
only: callers differentiate the converged root implicitly (`implicit.implicit_root`), never
through the iterations. Newton and the chord (modified Newton) method are two refresh settings of
the same iteration, as in optimistix's `_solver/newton_chord.py`.
"""

import dataclasses
import math
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from . import batching
from .solution import Result, flag


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Numerics of a Newton solve (hashable: static under jit).

    Attributes:
        tangent: "closed_form" (default: `beam.closed_form_tangent`, exact but for second-order
            terms in the elements' local rotations; measured: as few iterations as "exact" at a
            tenth of the cost) or "exact" (the autodiff Hessian of the strain energy). Both solve
            the same exact equations; only Newton's path differs. Rigid FK always uses its exact
            (autodiff) Jacobian.
        refresh: "adaptive" (default: the tangent is rebuilt on the first `tangent_refresh`
            iterations, then kept while each iteration cuts the residual at least tenfold and
            rebuilt when one does not: the paper's modified Newton-Raphson) or "always" (full
            Newton: rebuilt every iteration).
        tangent_refresh: Iterations that always rebuild under "adaptive" (>= 1); 3 covers a
            typical mechanism solve (3-4 iterations in the benchmark).
        tol: Convergence when the max abs residual is at or below tol, in the residual's units
            (N and N*mm for the beam solves, mm for rigid FK); finite and > 0.
        max_iterations: Cap on Newton iterations (per load step for frames), >= 1.
        max_backtracks: Step halvings of the line search when a step does not lower the
            residual, >= 0 (0: full Newton steps, no line search).
        nonmonotone: Full steps that raise the residual accepted before the line search halves
            steps, renewed at each new lowest residual (the watchdog of the module docstring),
            >= 0 (0: monotone backtracking), or None (default): the problem's own, 4 for
            `solve_frame` (`frame_solve.FRAME_NONMONOTONE`), 0 for the mechanism and rigid FK.
        load_steps: Load increments for `solve_frame` (continuation), >= 1.
    """

    tangent: str = "closed_form"
    refresh: str = "adaptive"
    tangent_refresh: int = 3
    tol: float = 1e-7
    max_iterations: int = 40
    max_backtracks: int = 8
    nonmonotone: int | None = None
    load_steps: int = 1

    def __post_init__(self):
        if self.tangent not in ("closed_form", "exact"):
            raise ValueError("SolverConfig.tangent must be 'closed_form' or 'exact', got "
                             f"{self.tangent!r}")
        if self.refresh not in ("adaptive", "always"):
            raise ValueError("SolverConfig.refresh must be 'adaptive' or 'always', got "
                             f"{self.refresh!r}")
        if not (isinstance(self.tol, int | float) and math.isfinite(self.tol) and self.tol > 0):
            raise ValueError(f"SolverConfig.tol must be a finite number > 0, got {self.tol!r}")
        for name, low in (("tangent_refresh", 1), ("max_iterations", 1), ("max_backtracks", 0),
                          ("nonmonotone", 0), ("load_steps", 1)):
            value = getattr(self, name)
            if name == "nonmonotone" and value is None:
                continue
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= low):
                raise ValueError(f"SolverConfig.{name} must be an int >= {low}, got {value!r}")


class Iterate(NamedTuple):
    """What `newton` ends with: the state `x`, its residual `r` and `aux`, `residual` (max abs),
    `iterations`, `converged`, the solver bits of the result code (`solution.Result`) and
    `history`: the max abs residual of the start and after each iteration,
    (max_iterations + 1,), NaN beyond the last (the convergence history)."""

    x: Any
    r: Any
    aux: Any
    residual: jax.Array
    iterations: jax.Array
    converged: jax.Array
    result: jax.Array
    history: jax.Array


def max_abs(tree):
    """Max abs entry over every leaf of a pytree (the residual norm of every solve)."""
    return jnp.max(jnp.stack([jnp.max(jnp.abs(a)) for a in jax.tree_util.tree_leaves(tree)]))


def all_finite(tree):
    """True when every entry of every leaf is finite."""
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(a)) for a in jax.tree_util.tree_leaves(tree)]))


def newton(residual, linearise, solve, retract, x0, config: SolverConfig) -> Iterate:
    """Damped Newton-Raphson from x0 (see the module docstring for the four callables).

    Returns:
        Iterate; where it did not converge, `x` is the last iterate (possibly non-finite: the
        caller decides what to return then) and `result` says why: MAX_ITERATIONS, NONFINITE or
        LINE_SEARCH_STALLED.
    """
    # Jitted, so that each is traced once (the starting residual and the line search's share one
    # trace, and so do the tangent's shape and its rebuild).
    residual, linearise = batching.jit(residual), batching.jit(linearise)
    allowance = config.nonmonotone or 0
    r0, aux0 = residual(x0)
    res0 = max_abs(r0)
    adaptive = config.refresh == "adaptive"
    factors0 = None
    if adaptive:
        factors0 = jax.tree_util.tree_map(jnp.zeros_like, jax.eval_shape(linearise, x0, aux0))

    def not_done(c):
        return (c["res"] > config.tol) & (c["it"] < config.max_iterations) & jnp.isfinite(c["res"])

    def step(c):
        x, r, aux, res = c["x"], c["r"], c["aux"], c["res"]
        if adaptive:
            rebuild = (c["it"] < config.tangent_refresh) | (res > 0.1 * c["res_prev"])
            factors = jax.lax.cond(rebuild, linearise, lambda *_: c["factors"], x, aux)
        else:
            factors = linearise(x, aux)
        dx = solve(factors, r, aux)

        # The full step first; it is taken even where it raises the residual while the watchdog
        # allows (`free` > 0), otherwise halved while the residual does not fall.
        allow = c["free"] > 0 if allowance else jnp.asarray(False)

        def trial(lam, k):
            x_t = retract(x, dx, lam)
            r_t, aux_t = residual(x_t)
            return {"lam": lam, "x": x_t, "r": r_t, "aux": aux_t, "res": max_abs(r_t), "k": k}

        def worse(t):
            finite = jnp.isfinite(t["res"])
            bad = (~(t["res"] < res) & ~(allow & (t["k"] == 0))) | ~finite
            return bad & (t["k"] < config.max_backtracks)

        # The full step is the loop's first pass (k = -1 enters it), so that the residual is
        # compiled once here, not once for the full step and once for the halvings (measured:
        # the first inverse's Newton program 11031 -> 9729 HLO instructions, its compile about
        # 0.4 s shorter on 2 cores, the batched inverse as fast).
        first = {"lam": jnp.asarray(2.0, res.dtype), "x": x, "r": r, "aux": aux, "res": res,
                 "k": jnp.asarray(-1)}
        t = jax.lax.while_loop(lambda t: (t["k"] < 0) | worse(t),
                               lambda t: trial(0.5 * t["lam"], t["k"] + 1), first)
        raised = ~(t["res"] < res) & jnp.isfinite(t["res"])
        # Stalled: the halvings ran out with the residual no lower and no allowance left (never
        # without a line search).
        stalled = raised & ~allow & (config.max_backtracks > 0)
        out = {"x": t["x"], "r": t["r"], "aux": t["aux"], "res": t["res"], "res_prev": res,
               "it": c["it"] + 1, "stalled": stalled,
               "history": c["history"].at[c["it"] + 1].set(t["res"])}
        if allowance:
            out["best"] = jnp.minimum(c["best"], t["res"])
            out["free"] = jnp.where(t["res"] < c["best"], allowance,
                                    jnp.where(raised, c["free"] - 1, c["free"]))
        if adaptive:
            out["factors"] = factors
        return out

    carry = {"x": x0, "r": r0, "aux": aux0, "res": res0, "res_prev": jnp.asarray(jnp.inf),
             "it": jnp.asarray(0), "stalled": jnp.asarray(False),
             "history": jnp.full(config.max_iterations + 1, jnp.nan, res0.dtype).at[0].set(res0)}
    if allowance:
        carry["best"], carry["free"] = res0, jnp.asarray(allowance)
    if adaptive:
        carry["factors"] = factors0
    c = jax.lax.while_loop(not_done, step, carry)
    finite = jnp.isfinite(c["res"]) & all_finite(c["x"])
    converged = (c["res"] <= config.tol) & finite
    result = jnp.where(converged, 0,
                       jnp.where(~finite, flag(True, Result.NONFINITE),
                                 jnp.where(c["stalled"], flag(True, Result.LINE_SEARCH_STALLED),
                                           flag(True, Result.MAX_ITERATIONS))))
    return Iterate(c["x"], c["r"], c["aux"], c["res"], c["it"], converged, result,
                   c["history"])
