"""Implicit differentiation of converged nonlinear solves: the one place that owns it.

A solve finds x* with F(x*, theta) = 0 by iterations that are never differentiated (no unrolling).
`implicit_root` returns x* with the derivatives of the implicit function theorem,
dx* = -(dF/dx)^-1 dF/dtheta dtheta, by a `jax.custom_jvp` rule: forward mode (jvp) solves the
tangent system once per tangent, reverse mode (grad, vjp) once per cotangent with its transpose,
and both work under `jit` and `vmap`. Where a solve did not converge its derivatives are zero, not
NaN (the caller reports the flag); callers pass a finite point there.
"""

import functools

import jax
import jax.numpy as jnp


def implicit_root(residual, solution, tangent_solve, converged=True):
    """x* with implicit derivatives: the root of `residual` found elsewhere.

    Args:
        residual: x -> F(x) (same pytree structure as x), closing over every differentiable
            parameter theta; its derivatives with respect to the closed-over values define those
            of x*.
        solution: The converged root (its own derivatives are ignored), finite.
        tangent_solve: (g, y) -> x with g(x) = y for g the linearisation of F at x* (a linear
            function); must be linear in y and transposable (no while loops on y). It may close
            over arrays (factorisations), which are not differentiated.
        converged: Bool scalar; where False the derivatives are zero.

    Returns:
        x* (equal to `solution`) carrying implicit derivatives.
    """
    solution = jax.lax.stop_gradient(solution)
    converged = jax.lax.stop_gradient(jnp.asarray(converged))
    # Closed-over tracers become explicit arguments, so that the rule below sees their tangents
    # (jax.lax.custom_root does the same, but its batching under jit mislays a batch axis here).
    f, consts = jax.closure_convert(residual, solution)
    solve, solve_consts = jax.closure_convert(
        lambda y: tangent_solve(lambda v: _linear(f, solution, consts, v), y), solution)
    solve_consts = jax.lax.stop_gradient(solve_consts)
    return _implicit(f, solve, solution, converged, tuple(consts), tuple(solve_consts))


def _linear(f, x, consts, v):
    return jax.jvp(lambda y: f(y, *consts), (x,), (v,))[1]


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _implicit(f, solve, solution, converged, consts, solve_consts):
    return solution


@_implicit.defjvp
def _implicit_jvp(f, solve, primals, tangents):
    solution, converged, consts, solve_consts = primals
    _, _, dconsts, _ = tangents
    _, rhs = jax.jvp(lambda *c: f(solution, *c), consts, dconsts)
    x = solve(rhs, *solve_consts)
    return solution, jax.tree_util.tree_map(lambda a: -jnp.where(converged, a, 0.0), x)


def dense_tangent_solve(g, y):
    """`tangent_solve` for a small flat unknown: forms dF/dx by pushing the unit vectors through g
    and solves densely (LU)."""
    n = y.shape[-1]
    jac = jax.vmap(g, out_axes=-1)(jnp.eye(n, dtype=y.dtype))
    return jnp.linalg.solve(jac, y)


def refined_solve(g, y, approximate_solve, steps: int = 2):
    """Solves g(x) = y with an approximate inverse and `steps` of iterative refinement against
    the exact linear map g: x <- x + approximate_solve(y - g(x)). The error falls by the
    approximation's relative error per step (measured for the mechanism's closed-form tangent:
    5e-4 at large loads and moments, so 3 steps leave 6e-11). A scan, so that the step is
    compiled once (and transposed once for reverse mode)."""

    def refine(x, _):
        r = jax.tree_util.tree_map(jnp.subtract, y, g(x))
        return jax.tree_util.tree_map(jnp.add, x, approximate_solve(r)), None

    return jax.lax.scan(refine, approximate_solve(y), None, length=steps)[0]


def reuse_value(fn, value, *args):
    """fn(*args) where its value is known already (`value`, computed without derivatives):
    derivatives are those of fn, and fn is evaluated only when differentiating."""

    @jax.custom_jvp
    def known(value, *args):
        return value

    @known.defjvp
    def known_jvp(primals, tangents):
        value, *args = primals
        _, *dargs = tangents
        _, out_dot = jax.jvp(fn, tuple(args), tuple(dargs))
        return value, out_dot

    return known(jax.lax.stop_gradient(value), *args)


def zero_derivatives_unless(converged, tree):
    """`tree` with its derivatives kept where `converged` and zeroed elsewhere (values unchanged);
    integer and boolean leaves pass through."""

    def mask(a):
        if not jnp.issubdtype(jnp.result_type(a), jnp.floating):
            return a
        return jnp.where(converged, a, jax.lax.stop_gradient(a))

    return jax.tree_util.tree_map(mask, tree)
