"""Frozen dataclasses as JAX pytrees: the containers of designs and results.

`dataclass` registers a frozen dataclass whose fields are leaves, except those declared with
`static_field` (hashable metadata that sets shapes or selects code: mesh sizes, the beam model).
Unflattening skips `__init__`: JAX rebuilds the same structure around tracers, batched arrays and
cotangents (inside `jit`, `vmap`, `grad`), where validation must not run.

Both kinds, and the NamedTuples a program returns, are registered for `jax.export`
serialization (`serializable`), so that a traced program can be stored with its input and output
structure (`batching`'s program cache); static metadata is written as JSON, never pickled.
"""

import dataclasses
import json

import jax


_STATIC_TYPES = {}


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
    _register(jax.export.register_pytree_node_serialization, cls, serialized_name=_name(cls),
              serialize_auxdata=dump_static, deserialize_auxdata=load_static)
    return cls


_stale = []


def _register(register, cls, **kwargs):
    """A serialization registration; a module reloaded (IPython's autoreload) finds its old
    classes registered under the same names: then the stored programs are off for the process
    (`export_registry_current`), as they would rebuild the old classes."""
    try:
        register(cls, **kwargs)
    except ValueError as error:
        if "Duplicate serialization registration" not in str(error):
            raise
        _stale.append(cls)


def export_registry_current() -> bool:
    """False once a module of the package has been reloaded in this process (see `_register`)."""
    return not _stale


def serializable(cls):
    """Registers a NamedTuple pytree, or a frozen dataclass used as static metadata (a beam
    model), for `jax.export` serialization; returns `cls`."""
    if issubclass(cls, tuple):
        _register(jax.export.register_namedtuple_serialization, cls, serialized_name=_name(cls))
    else:
        _STATIC_TYPES[_name(cls)] = cls
    return cls


def _name(cls):
    return f"{cls.__module__}.{cls.__qualname__}"


def _encode(value):
    if dataclasses.is_dataclass(value) and _name(type(value)) in _STATIC_TYPES:
        return {"type": _name(type(value)), "fields": {f.name: _encode(getattr(value, f.name))
                                                       for f in dataclasses.fields(value)}}
    if isinstance(value, tuple):
        return {"tuple": [_encode(v) for v in value]}
    if value is None or isinstance(value, bool | int | float | str):
        return value
    raise TypeError(f"static pytree metadata of type {type(value).__name__} is not serializable")


def _decode(value):
    if isinstance(value, dict) and "tuple" in value:
        return tuple(_decode(v) for v in value["tuple"])
    if isinstance(value, dict):
        return _STATIC_TYPES[value["type"]](**{k: _decode(v) for k, v in value["fields"].items()})
    return value


def dump_static(aux) -> bytes:
    """A pytree's static metadata as JSON bytes (the stored programs' auxdata)."""
    return json.dumps(_encode(aux)).encode()


def load_static(data: bytes):
    """The inverse of `dump_static`."""
    return _decode(json.loads(data.decode()))
