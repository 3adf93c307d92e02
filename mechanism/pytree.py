"""Frozen dataclasses as JAX pytrees: the containers of designs and results.

`dataclass` registers a frozen dataclass whose fields are leaves, except those declared with
`static_field` (hashable metadata that sets shapes or selects code: mesh sizes, the beam model).
Unflattening skips `__init__`: JAX rebuilds the same structure around tracers, batched arrays and
cotangents (inside `jit`, `vmap`, `grad`), where validation must not run.
"""

import dataclasses

import jax


def static_field(default=dataclasses.MISSING):
    """A dataclass field kept as static pytree metadata (hashable; not a leaf)."""
    return dataclasses.field(default=default, metadata={"static": True})


def dataclass(cls):
    """Makes `cls` a frozen dataclass registered as a pytree (see the module docstring)."""
    cls = dataclasses.dataclass(frozen=True)(cls)
    fields = dataclasses.fields(cls)
    data = tuple(f.name for f in fields if not f.metadata.get("static", False))
    meta = tuple(f.name for f in fields if f.metadata.get("static", False))

    def flatten_with_keys(obj):
        children = tuple((jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in data)
        return children, tuple(getattr(obj, n) for n in meta)

    def flatten(obj):
        return tuple(getattr(obj, n) for n in data), tuple(getattr(obj, n) for n in meta)

    def unflatten(aux, children):
        obj = object.__new__(cls)
        for n, v in zip(data, children, strict=True):
            object.__setattr__(obj, n, v)
        for n, v in zip(meta, aux, strict=True):
            object.__setattr__(obj, n, v)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls
