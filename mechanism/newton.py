"""Damped Newton-Raphson for small dense systems (the rigid forward kinematics).

One `lax.while_loop`, no Python loop over iterations, so it jits once and vmaps over poses and
designs. Each solve reports whether it converged, its iteration count and its residual. The root
is differentiable with respect to `args` by implicit differentiation (`implicit.implicit_root`),
never through the iterations.
"""

import dataclasses
from typing import NamedTuple

import jax
import jax.numpy as jnp

from .implicit import dense_tangent_solve, implicit_root


@dataclasses.dataclass(frozen=True)
class NewtonConfig:
    """Numerics of a Newton solve (hashable: passed to jit as a static argument).

    Attributes:
        tol: Convergence when max |residual| <= tol, in the residual's units.
        max_iterations: Cap on Newton iterations.
        max_backtracks: Step halvings tried when a full step raises the residual norm.
    """

    tol: float = 1e-11
    max_iterations: int = 50
    max_backtracks: int = 12


class NewtonResult(NamedTuple):
    """Outcome of a Newton solve: root `x`, `converged` flag, `iterations`, `residual` (max abs)."""

    x: jax.Array
    converged: jax.Array
    iterations: jax.Array
    residual: jax.Array


def newton_solve(fn, x0, args, config: NewtonConfig = NewtonConfig()) -> NewtonResult:
    """Finds x with fn(x, args) = 0 by Newton's method with a backtracking line search.

    Args:
        fn: Residual function (x, args) -> array of x's shape; traceable by JAX.
        x0: Starting point, shape (n,).
        args: Pytree of data passed to fn; x is differentiable with respect to it (implicit
            function theorem; zero derivatives where the solve did not converge).
        config: Tolerance and iteration caps.

    Returns:
        NewtonResult; x is the last iterate when the solve did not converge (x0 where that is
        not finite).
    """
    fixed = jax.lax.stop_gradient(args)
    def norm(r):
        return jnp.max(jnp.abs(r))

    def residual(x):
        return fn(x, fixed)

    def not_done(state):
        x, r, it = state
        return (norm(r) > config.tol) & (it < config.max_iterations) & jnp.all(jnp.isfinite(r))

    def step(state):
        x, r, it = state
        jac = jax.jacfwd(residual)(x)
        dx = -jnp.linalg.solve(jac, r)
        r0 = norm(r)

        def shrink(carry):
            lam, _, _, k = carry
            lam = 0.5 * lam
            x_try = x + lam * dx
            return lam, x_try, residual(x_try), k + 1

        def worse(carry):
            _, _, r_try, k = carry
            bad = ~(norm(r_try) < r0) | ~jnp.all(jnp.isfinite(r_try))
            return bad & (k < config.max_backtracks)

        x_full = x + dx
        _, x_new, r_new, _ = jax.lax.while_loop(worse, shrink, (1.0, x_full, residual(x_full), 0))
        return x_new, r_new, it + 1

    x0 = jax.lax.stop_gradient(jnp.asarray(x0, dtype=jnp.float64))
    r0 = residual(x0)
    x, r, it = jax.lax.while_loop(not_done, step, (x0, r0, jnp.asarray(0)))
    res = norm(r)
    finite = jnp.all(jnp.isfinite(x))
    converged = (res <= config.tol) & finite
    x = implicit_root(lambda y: fn(y, args), jnp.where(finite, x, x0), dense_tangent_solve,
                      converged)
    return NewtonResult(x, converged, it, res)
