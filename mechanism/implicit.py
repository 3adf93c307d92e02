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
import numpy as np


def implicit_root(residual, solution, tangent_solve, args, converged=True):
    """x* with implicit derivatives: the root of `residual` found elsewhere.

    Args:
        residual: (x, args) -> F(x; args), same pytree structure as x. Its derivatives with
            respect to `args` define those of x*. It must close over nothing traced: every
            array it needs comes through `args`.
        solution: The converged root (its own derivatives are ignored), finite.
        tangent_solve: (g, y, args) -> x with g(x) = y for g the linearisation of F at x* (a
            linear function); linear in y and transposable (no while loops on y). `args` come
            without derivatives (it may factorise from them); it closes over nothing traced.
        args: Pytree of the parameters theta (arrays).
        converged: Bool scalar; where False the derivatives are zero.

    Returns:
        x* (equal to `solution`) carrying implicit derivatives. The tangent solve is traced
        only where x* is differentiated.
    """
    return _implicit(residual, tangent_solve, jax.lax.stop_gradient(solution),
                     jax.lax.stop_gradient(jnp.asarray(converged)), args)


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1))
def _implicit(residual, tangent_solve, solution, converged, args):
    return solution


@_implicit.defjvp
def _implicit_jvp(residual, tangent_solve, primals, tangents):
    solution, converged, args = primals
    _, _, dargs = tangents
    fixed = jax.lax.stop_gradient(args)
    # One linearisation at the root serves the right-hand side and every product of the solve.
    _, linear = jax.linearize(residual, solution, fixed)
    rhs = linear(jax.tree_util.tree_map(jnp.zeros_like, solution), dargs)
    no_dargs = jax.tree_util.tree_map(_zero_tangent, fixed)
    x = tangent_solve(lambda v: linear(v, no_dargs), rhs, fixed)
    return solution, jax.tree_util.tree_map(lambda a: -jnp.where(converged, a, 0.0), x)


def _zero_tangent(a):
    if jnp.issubdtype(jnp.result_type(a), jnp.inexact):
        return jnp.zeros_like(a)
    return np.zeros(jnp.shape(a), dtype=jax.dtypes.float0)


def dense_tangent_solve(g, y, args=None):
    """`tangent_solve` for a small flat unknown: forms dF/dx by pushing the unit vectors through g
    and solves densely (LU); `args` unused."""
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
