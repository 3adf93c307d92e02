"""The one batching path of the solves: padded buckets, `jax.shard_map` over a device mesh, chunks.

A solve of one pose, `one(design, x, load, *static)`, becomes a solve of a batch (`batched`):

- the batch is padded (with copies of its first row) to a bucket size, so that a new batch size
  reuses a compiled executable: one pose alone, or `CHUNK * devices * c` poses for c in
  `BUCKETS`; a larger batch runs as several calls of the largest bucket;
- one jitted program per bucket splits the poses over the devices of a mesh (`jax.make_mesh`
  over every device, axis "batch"; the design replicated) with `jax.shard_map`;
- on each device, `lax.map` runs chunks of `CHUNK` poses one after another, each chunk under
  `vmap`. One vmap over a large batch keeps every pose iterating until the slowest converges and
  builds tangents too large for the caches; chunks of 8 measured fastest per pose on 2 CPU cores
  (experiments/README.md, "Measured behind the defaults");
- the bucket programs have no collectives, and on several devices nothing else sees a sharded
  array: a concrete batch is sliced on the host and its outputs are joined there, returned on
  the default device; traced outputs are replicated over the mesh (see `_runner`: eager programs
  on sharded arrays deadlocked XLA:CPU).

Traced and concrete calls run the same program. With the caches on, a call on concrete arrays
runs the program stored by `jax.export` under the name its caller gives (`cache.stored`: traced
once, in an earlier process if one stored it): a warm process skips tracing, which is most of
what is left once the compiled executable comes from disk. On a multi-core CPU, call
`use_cpu_cores()` before the first solve to make one device per core (faster: one device keeps
about 1.2 cores busy; experiments/README.md). On several GPUs nothing changes;
on several hosts, call `jax.distributed.initialize()` first in every process: the mesh then
spans every host's devices (see the README).

Also here: the checks and reshapes that turn a user's (..., 6) array into a flat batch and back.
"""

import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
from jax.sharding import PartitionSpec as P

from . import cache


CHUNK = 8
BUCKETS = (1, 4, 16, 64)   # chunks per device

COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}
"""XLA options of the toolkit's own compiled programs (`jit`): without the CPU fusion emitters
the solves compile faster and run no slower (measured: experiments/README.md, "Measured behind
the defaults"). Other backends ignore it. `use_toolkit_xla_flags` gives every program of the
process the same (importing `mechanism` calls it)."""

XLA_FLAGS = "--xla_cpu_use_fusion_emitters=false"
"""`COMPILER_OPTIONS` as XLA flags, for the programs that JAX compiles itself: those of eager
`jax.grad` (its linearised and transposed programs take no compiler options) and a user's own
`jax.jit` around a solve (their effect on the first gradient: experiments/README.md)."""


def use_toolkit_xla_flags() -> bool:
    """Adds `XLA_FLAGS` to the environment variable XLA_FLAGS, which XLA reads once, when JAX's
    backend starts (importing `mechanism` calls this; it starts nothing). A setting of the same
    option already in XLA_FLAGS is the user's and stays. Returns True where the flags were
    added (the backend may still have started before: then they take no effect, and the
    toolkit's own programs keep their `COMPILER_OPTIONS`)."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_cpu_use_fusion_emitters" in flags:
        return False
    os.environ["XLA_FLAGS"] = (flags + " " + XLA_FLAGS).strip()
    return True


def jit(fun=None, **kwargs):
    """`jax.jit` with the toolkit's `COMPILER_OPTIONS` where it compiles a program of its own (a
    decorator, also under functools.partial); inside someone else's trace (jit, grad, vmap), where
    JAX accepts no compiler options, the plain jit, whose program the outer one compiles."""
    if fun is None:
        return functools.partial(jit, **kwargs)
    tuned = jax.jit(fun, compiler_options=COMPILER_OPTIONS, **kwargs)
    plain = jax.jit(fun, **kwargs)

    @functools.wraps(fun)
    def call(*args, **kw):
        if any(is_traced(x) for x in jax.tree_util.tree_leaves((args, kw))):
            return plain(*args, **kw)
        try:
            return tuned(*args, **kw)
        except ValueError as error:  # concrete arguments inside an outer trace
            if "compiler_options" not in str(error):
                raise
            return plain(*args, **kw)

    return call


def is_traced(x) -> bool:
    """True for a JAX tracer (inside jit, grad, vmap): such values cannot be inspected."""
    return isinstance(x, jax.core.Tracer)


def check_finite(name: str, x):
    """Raises ValueError for a concrete non-finite input; traced input passes (the solve's
    result code says NONFINITE instead)."""
    if is_traced(x):
        return
    if not np.all(np.isfinite(np.asarray(x, dtype=np.float64))):
        raise ValueError(f"{name} contains non-finite values: {np.asarray(x)}")


def as_batch(name: str, x, width: int = 6):
    """A (..., width) input as a flat (n, width) float64 batch and its leading shape; concrete
    input stays on the host (numpy). Raises ValueError for a wrong shape or non-finite values."""
    x = jnp.asarray(x, dtype=jnp.float64) if is_traced(x) else np.asarray(x, dtype=np.float64)
    if x.ndim == 0 or x.shape[-1] != width:
        raise ValueError(f"{name} must have shape (..., {width}), got {x.shape}")
    check_finite(name, x)
    return x.reshape(-1, width), x.shape[:-1]


def broadcast_batch(name: str, x, lead, width: int = 6):
    """`x` broadcast to the leading shape `lead` and flattened to (n, width), checked as in
    `as_batch` (for loads and starting poses that may be shared by every pose)."""
    xnp = jnp if is_traced(x) else np
    x = xnp.asarray(x, dtype=xnp.float64)
    if x.ndim == 0 or x.shape[-1] != width:
        raise ValueError(f"{name} must have shape (..., {width}), got {x.shape}")
    check_finite(name, x)
    return xnp.broadcast_to(x, tuple(lead) + (width,)).reshape(-1, width)


def batch_with_load(name: str, x, load):
    """A (..., 6) input and a wrench broadcast to it, as flat (n, 6) batches and the leading
    shape; checks shapes and finiteness (concrete values) and raises ValueError."""
    flat, lead = as_batch(name, x)
    load = np.zeros(6) if load is None else load
    xnp = jnp if is_traced(load) else np
    if xnp.shape(load)[-1:] != (6,):
        raise ValueError("load must be a wrench [Fx, Fy, Fz N, Mx, My, Mz N*mm], got shape "
                         f"{xnp.shape(load)}")
    return flat, broadcast_batch("load", load, lead), lead


def extensions_batch(extensions, lead):
    """Strut extensions (mm) broadcast to the leading shape and flattened to (n, 6), zero where
    None; concrete values checked for shape and finiteness (ValueError)."""
    if extensions is None:
        return np.zeros((int(np.prod(lead, dtype=int)), 6))
    return broadcast_batch("extensions", extensions, lead)


@functools.partial(jit, static_argnums=1)
def unbatch(tree, lead):
    """The leading axis of every leaf back to the shape `lead` (one compiled call for the tree)."""
    return jax.tree_util.tree_map(lambda a: a.reshape(lead + a.shape[1:]), tree)


def use_cpu_cores(n: int | None = None) -> bool:
    """Makes `n` CPU devices (default: one per core) for the solves to split their batches over,
    where JAX's CPU backend has not started yet (call it before the first computation; importing
    `mechanism` starts nothing). One device keeps about 1.2 cores busy: a batched inverse ran
    2.1x faster on 2 devices than on one, on 2 cores. A no-op on GPUs (the CPU backend is not
    theirs), where the devices were made already, and, for the default n, where `XLA_FLAGS`
    sets a device count of its own (returns False).

    Args:
        n: CPU devices to make, >= 1 (None: `os.cpu_count()`).

    Returns:
        True where the setting took effect.
    """
    if n is None and "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
        return False
    n = (os.cpu_count() or 1) if n is None else int(n)
    if n < 1:
        raise ValueError(f"use_cpu_cores needs n >= 1, got {n}")
    try:
        jax.config.update("jax_num_cpu_devices", n)
    except RuntimeError:   # the backend already started: its devices stay
        return False
    return True


@functools.cache
def device_mesh():
    """The 1D mesh (axis "batch") over every device that batches are split over."""
    return jax.make_mesh((jax.device_count(),), ("batch",),
                         axis_types=(jax.sharding.AxisType.Auto,))


def bucket_size(n: int, chunk: int = CHUNK) -> int:
    """The padded size a batch of n runs at: 1 for one pose, else the smallest bucket
    chunk * devices * c (c in BUCKETS) holding n, at most the largest."""
    if n == 1:
        return 1
    per = chunk * device_mesh().size
    for c in BUCKETS:
        if n <= per * c:
            return per * c
    return per * BUCKETS[-1]


@functools.partial(jit, static_argnums=1)
def _assemble(parts, lead):
    """Traced outputs: the bucket calls' padded outputs joined, cut to the batch and shaped to
    `lead`, in one program, replicated over the mesh where it has several devices (so that what
    a caller computes from them eagerly needs no collectives: see `_runner`)."""
    n = int(np.prod(lead, dtype=int))

    def join(*leaves):
        a = leaves[0] if len(leaves) == 1 else jnp.concatenate(leaves)
        return a[:n].reshape(lead + a.shape[1:])

    out = jax.tree_util.tree_map(join, *parts)
    if device_mesh().size > 1:
        out = jax.lax.with_sharding_constraint(
            out, jax.sharding.NamedSharding(device_mesh(), P()))
    return out


def _gather(parts, lead):
    """Concrete outputs: the bucket calls' padded outputs copied to the host shard by shard,
    joined, cut to the batch and shaped to `lead`, as arrays on the default device."""
    n = int(np.prod(lead, dtype=int))

    def join(*leaves):
        a = np.concatenate([np.asarray(x) for x in leaves])
        return jnp.asarray(a[:n].reshape(lead + a.shape[1:]))

    return jax.tree_util.tree_map(join, *parts)


def _on_host(tree):
    """The concrete leaves of `tree` as host numpy arrays (a sharded array's shards copied, no
    program run), traced ones as they are."""
    return jax.tree_util.tree_map(lambda a: a if is_traced(a) else np.asarray(a), tree)


def _size(xs):
    return jax.tree_util.tree_leaves(xs)[0].shape[0]


def _pad(a, size):
    n = a.shape[0]
    if n == size:
        return a
    xnp = jnp if is_traced(a) else np
    return xnp.concatenate([a, xnp.broadcast_to(a[:1], (size - n,) + a.shape[1:])])


def batched(one, name: str, chunk: int = CHUNK):
    """one(design, *xs, *static) for one pose -> run(design, xs, static=(), lead=None) over a
    batch: `xs` a tuple of arrays (or pytrees of them) with a common leading axis n, `static` a
    tuple of hashable arguments (solver config, beam model); the outputs get the leading shape
    `lead` (default (n,)) (see the module docstring). The design is replicated on every device.
    `name`, unique in the package ("kinematics.rigid_ik"), keys the stored programs
    (`cache.stored`)."""
    return _runner(bucket_program(one, name, chunk), chunk)


def batched_pair(first, second, names: tuple[str, str], chunk: int = CHUNK):
    """Two programs per bucket: first(design, *xs, *static) on values only (design and xs
    without derivatives), then second(design, *xs, first's output, *static); run as `batched`'s.
    Under `jax.grad` the first runs on concrete values, as its own program: a solve's Newton
    iterations are compiled once for values and gradients alike, and the reverse pass is built
    for the second alone. `names`: the two programs' names, as `batched`'s."""
    settle, finish = bucket_program(first, names[0], chunk), bucket_program(second, names[1], chunk)

    def call(design, xs, static):
        fixed = jax.tree_util.tree_map(
            lambda a: jax.lax.stop_gradient(a) if is_traced(a) else a, (design, xs))
        return finish(design, xs + (settle(*fixed, static),), static)

    return _runner(call, chunk)


def bucket_program(one, name: str, chunk: int = CHUNK):
    """The program of `batched` for one bucket: call(design, xs, static) on xs padded to a
    bucket size, outputs padded alike (see the module docstring); `name` as `batched`'s."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"a batched program needs a name, got {name!r}")

    def program(design, xs, static):
        def vone(design, xs):
            return jax.vmap(lambda *x: one(design, *x, *static))(*xs)

        if _size(xs) == 1:
            return vone(design, xs)

        def on_device(design, xs):
            split = lambda a: a.reshape((-1, chunk) + a.shape[1:])  # noqa: E731
            out = jax.lax.map(lambda c: vone(design, c), jax.tree_util.tree_map(split, xs))
            return jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[2:]), out)

        return jax.shard_map(on_device, mesh=device_mesh(), in_specs=(P(), P("batch")),
                             out_specs=P("batch"), check_vma=False)(design, xs)

    # Named for what it computes, in JAX's logs and XLA's dumps ("jit(equilibrium_settle_inverse)")
    program.__name__ = program.__qualname__ = name.replace(".", "_")
    traced = jit(program, static_argnums=2)
    exportable = jax.jit(program, static_argnums=2)

    def call(design, xs, static):
        if not cache.storing() or any(is_traced(x) for x in jax.tree_util.tree_leaves((design,
                                                                                        xs))):
            return traced(design, xs, static)
        return cache.stored(f"{name}/{chunk}", exportable, design, xs, static,
                            mesh=device_mesh(), jit=jit, compiler_options=COMPILER_OPTIONS)

    return call


def _runner(call, chunk):
    # On several devices of one host, no program that this runs outside the bucket programs
    # (which have no collectives) sees a sharded array: concrete inputs are sliced and padded on
    # the host, concrete outputs joined there and returned on the default device (`_gather`),
    # traced outputs (and a multi-host run's) replicated over the mesh (`_assemble`). Eager
    # programs on sharded arrays are collective ones (an all-gather per slice of a leaf), and
    # XLA:CPU deadlocks with many of them in flight: a device's part of one waits in its
    # rendezvous while the other device's part waits for a place among that device's 32
    # in-flight computations, held by parts of later ones (jaxlib 0.10.2, measured: the modal
    # solve of 1000 poses on 2 devices aborted after 40 s; experiments/xla_cpu_deadlock.py
    # reproduces it in plain JAX).
    def run(design, xs, static=(), lead=None):
        # The host path where a batch is split over one host's devices; one device has no
        # collectives to fear, and several hosts' arrays are not all on any one host.
        host = device_mesh().size > 1 and jax.process_count() == 1
        xs = _on_host(tuple(xs)) if host else tuple(xs)
        n = _size(xs)
        size = bucket_size(n, chunk)
        parts = tuple(call(design, jax.tree_util.tree_map(
            lambda a, start=start: _pad(a[start:start + size], size), xs), tuple(static))
            for start in range(0, n, size))
        lead_ = (n,) if lead is None else tuple(lead)
        if host and not any(is_traced(x) for x in jax.tree_util.tree_leaves(parts)):
            return _gather(parts, lead_)
        return _assemble(parts, lead_)   # inside a trace, on one device, or over hosts

    return run
