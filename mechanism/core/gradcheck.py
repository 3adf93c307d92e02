"""Gradient checker: automatic derivatives against central finite differences, per parameter group.

For users debugging their own objectives as much as for the test suite:

    report = check_gradients(lambda d, pose: mech.solve_inverse(d, pose).corrected, design,
                             args=(pose,))
    worst = max(r.error for r in report.values())

A random cotangent c reduces the output to the scalar phi = <c, fn(params)>; each parameter group
(by default one per float leaf, named by its path, e.g. "hinge_material.youngs_modulus") gets a
random direction v, and the directional derivative grad(phi) . v from one reverse pass (or a jvp)
is compared with central differences of phi along v, second order
(phi(+h) - phi(-h)) / 2h and fourth order (8 (phi(+h) - phi(-h)) - (phi(+2h) - phi(-2h))) / 12h,
and sixth order (45 (phi(+h) - phi(-h)) - 9 (phi(+2h) - phi(-2h)) + (phi(+3h) - phi(-3h))) / 60h,
for a sweep of steps h (relative to each leaf's magnitude, at least 1). The best relative error
|ad - fd| / max(|ad|, |fd|) per group is reported with its step and order: too large a step leaves
truncation error, too small a step the round-off and solver noise of phi.
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import batching


class GroupCheck(NamedTuple):
    """One parameter group: best relative `error`, the `step` (relative) and FD `order` that gave
    it, the automatic directional derivative `ad` and the finite difference `fd` there."""

    error: float
    step: float
    order: int
    ad: float
    fd: float


STEPS = (1e-2, 1e-3, 1e-4, 1e-5, 1e-6)
# central-difference weights w_k of phi(+kh) - phi(-kh), k = 1, 2, 3, per order; fd = sum / h
_WEIGHTS = {2: (1 / 2,), 4: (2 / 3, -1 / 12), 6: (3 / 4, -3 / 20, 1 / 60)}


def leaf_groups(params):
    """One group per float leaf: {path name: [leaf index]}."""
    paths = jax.tree_util.tree_flatten_with_path(params)[0]
    groups = {}
    for i, (path, leaf) in enumerate(paths):
        if jnp.issubdtype(jnp.result_type(leaf), jnp.floating):
            name = jax.tree_util.keystr(path, simple=True, separator=".")
            groups[name or f"leaf{i}"] = [i]
    return groups


@functools.lru_cache(maxsize=32)   # the programs of the last 32 (function, mode) pairs: a
def _compiled(fn, mode):           # loop over fresh lambdas does not keep every one alive
    def outputs(params, args):
        out = fn(params, *args)
        return {k: jnp.asarray(v) for k, v in out.items()} if isinstance(out, dict) \
            else {"": jnp.asarray(out)}

    def phi(params, c, args):            # one scalar per output: <c_k, out_k>
        out = outputs(params, args)
        return jnp.stack([jnp.sum(out[k] * c[k]) for k in sorted(out)])

    if mode == "reverse":
        def derivative(p, c, v, args):
            value, pullback = jax.vjp(lambda q: phi(q, c, args), p)
            rows = jax.vmap(pullback)(jnp.eye(value.shape[0]))[0]
            return jax.vmap(lambda row: _dot(row, v))(rows)
    else:
        def derivative(p, c, v, args):
            return jax.jvp(lambda q: phi(q, c, args), (p,), (v,))[1]
    batch = batching.jit(jax.vmap(phi, in_axes=(0, None, None)))
    return batching.jit(derivative), batch, functools.partial(jax.eval_shape, outputs)


def _dot(a, b):
    return sum(jnp.sum(x * y) for x, y in zip(jax.tree_util.tree_leaves(a),
                                              jax.tree_util.tree_leaves(b), strict=True))


def check_gradients(fn, params, args=(), groups=None, steps=STEPS, orders=(2, 4),
                    mode: str = "reverse", seed: int = 0, chunk: int = 256, floor: float = 0.0):
    """Checks the derivatives of fn(params, *args) with respect to params.

    Args:
        fn: (params, *args) -> array, or a dict of arrays (each output checked on its own,
            reported as "output:group"); params a pytree (e.g. a Design, or (design, pose)).
            Must be hashable (a module-level function or a lambda kept alive): its compiled
            derivative and batch evaluation are cached on it.
        params: Where to check.
        args: Further inputs, not differentiated (passed traced: no recompile across cases).
        groups: {name: [leaf indices]} (default `leaf_groups`).
        steps: Relative step sizes swept.
        orders: Finite-difference orders tried (any of 2, 4, 6).
        mode: "reverse" (one grad for all groups) or "forward" (a jvp per group).
        seed: Seed of the cotangent and the directions.
        chunk: Perturbed points evaluated per batched call.
        floor: Errors are relative to max(|ad|, |fd|, floor * D), D the largest |ad| over the
            groups of the same output: a group whose derivative is tiny against the others is
            judged against that scale, not against its own size, where solver noise in the
            finite differences would dominate (0: purely relative).

    Returns:
        {group name: GroupCheck} ({"output:group": ...} for dict outputs).
    """
    if mode not in ("reverse", "forward"):
        raise ValueError(f"mode must be 'reverse' or 'forward', got {mode!r}")
    if not orders or not set(orders) <= set(_WEIGHTS):
        raise ValueError(f"orders must be among 2, 4, 6, got {orders}")
    groups = leaf_groups(params) if groups is None else groups
    derivative, batch, shape = _compiled(fn, mode)
    leaves, tree = jax.tree_util.tree_flatten(params)
    leaves = [np.asarray(x, np.float64) if jnp.issubdtype(jnp.result_type(x), jnp.floating)
              else x for x in leaves]
    rng = np.random.default_rng(seed)
    out = shape(params, args)
    c = {k: jnp.asarray(rng.normal(size=v.shape)) for k, v in out.items()}
    names = sorted(out)

    directions, ad = {}, {}
    for name, index in groups.items():
        v = [np.zeros_like(x) if i not in index else
             rng.normal(size=np.shape(x)) * max(float(np.nanmax(np.abs(x), initial=0.0)), 1.0)
             for i, x in enumerate(leaves)]
        directions[name] = v
        ad[name] = np.asarray(derivative(params, c, jax.tree_util.tree_unflatten(tree, v), args))

    reach = max(orders) // 2
    offsets = tuple(k for k in range(-reach, reach + 1) if k)
    points, keys = [], []
    for name, v in directions.items():
        for h in steps:
            for k in offsets:
                points.append([x + k * h * dv if isinstance(x, np.ndarray) else x
                               for x, dv in zip(leaves, v, strict=True)])
                keys.append((name, h, k))
    values = []
    size = min(chunk, len(points))
    for start in range(0, len(points), size):
        part = points[start:start + size]
        part = part + [part[0]] * (size - len(part))     # one batch shape: one compile
        stacked = [np.stack([p[i] for p in part]) for i in range(len(leaves))]
        values.append(np.asarray(batch(jax.tree_util.tree_unflatten(tree, stacked), c, args)))
    phi = dict(zip(keys, np.concatenate(values)[:len(points)], strict=True))

    report = {}
    for j, output in enumerate(names):
        largest = max(abs(float(ad[name][j])) for name in directions)
        for name in directions:
            best = None
            for h in steps:
                p = {k: phi[(name, h, k)][j] for k in offsets}
                a = float(ad[name][j])
                for order in orders:
                    fd = float(sum(w * (p[k] - p[-k])
                                   for k, w in enumerate(_WEIGHTS[order], 1)) / h)
                    scale = max(abs(a), abs(fd), floor * largest)
                    error = 0.0 if scale == 0 else abs(a - fd) / scale
                    if best is None or error < best.error:
                        best = GroupCheck(error, h, order, a, fd)
            report[f"{output}:{name}" if output else name] = best
    return report


def worst(report):
    """(group name, GroupCheck) with the largest error in a `check_gradients` report."""
    return max(report.items(), key=lambda item: item[1].error)
