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


def implicit_root(residual, solution, tangent_solve, args, converged=True, aux=None):
    """x* with implicit derivatives: the root of `residual` found elsewhere.

    Args:
        residual: (x, args) -> F(x; args), same pytree structure as x; or (F, outputs) where
            `aux` is given. Its derivatives with respect to `args` define those of x*. It must
            close over nothing traced: every array it needs comes through `args`.
        solution: The converged root (its own derivatives are ignored), finite.
        tangent_solve: (g, y, args) -> x with g(x) = y for g the linearisation of F at x* (a
            linear function); linear in y and transposable (no while loops on y). `args` come
            without derivatives (it may factorise from them); it closes over nothing traced.
        args: Pytree of the parameters theta (arrays).
        converged: Bool scalar; where False the derivatives of x* (and of the outputs) are
            zero.
        aux: The value at the root of the outputs that `residual` computes beside F (forces
            beside their balance), known already: they are returned with their derivatives
            from the same linearisation, and not evaluated again.

    Returns:
        x* (equal to `solution`) carrying implicit derivatives, or (x*, outputs) where `aux` is
        given. The tangent solve is traced only where x* is differentiated.
    """
    has_aux = aux is not None
    out = _implicit(residual, tangent_solve, has_aux, jax.lax.stop_gradient(solution),
                    jax.lax.stop_gradient(aux), jax.lax.stop_gradient(jnp.asarray(converged)),
                    args)
    return out if has_aux else out[0]


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2))
def _implicit(residual, tangent_solve, has_aux, solution, aux, converged, args):
    return solution, aux


@_implicit.defjvp
def _implicit_jvp(residual, tangent_solve, has_aux, primals, tangents):
    solution, aux, converged, args = primals
    dargs = tangents[-1]
    fixed = jax.lax.stop_gradient(args)
    # One linearisation at the root serves the right-hand side, every product of the solve and
    # the outputs' derivatives.
    _, linear = jax.linearize(residual, solution, fixed)
    balance = (lambda dx, da: linear(dx, da)[0]) if has_aux else linear
    rhs = balance(jax.tree_util.tree_map(jnp.zeros_like, solution), dargs)
    no_dargs = jax.tree_util.tree_map(_zero_tangent, fixed)
    x = tangent_solve(lambda v: balance(v, no_dargs), rhs, fixed)
    dx = jax.tree_util.tree_map(lambda a: -jnp.where(converged, a, 0.0), x)
    daux = aux
    if has_aux:
        daux = jax.tree_util.tree_map(lambda a: jnp.where(converged, a, 0.0),
                                      linear(dx, dargs)[1])
    return (solution, aux), (dx, daux)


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


def zero_derivatives_unless(converged, tree):
    """`tree` with its derivatives kept where `converged` and zeroed elsewhere (values unchanged);
    integer and boolean leaves pass through."""

    def mask(a):
        if not jnp.issubdtype(jnp.result_type(a), jnp.floating):
            return a
        return jnp.where(converged, a, jax.lax.stop_gradient(a))

    return jax.tree_util.tree_map(mask, tree)
