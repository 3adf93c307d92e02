"""The persistent caches, offered to users as one call (off unless asked for), and the stored
programs.

A fresh Python spends its first solve tracing and compiling. With the caches on, a later process
loads both from disk instead (measured in `experiments.benchmark`, key `first_call`, and
experiments/README.md, "Measured behind the defaults"):
JAX's persistent compilation cache holds the compiled executables, and `programs/` beside it the
solves' traced programs (`jax.export` artifacts, run by `stored` for calls on concrete arrays;
keyed by the name the caller gives, the toolkit's source, JAX's version, the devices, the shapes
and the static arguments, so an edit or an upgrade writes new ones). A library does not write to
the disk unasked: importing `mechanism` turns the caches on only where the environment variable
HEXAFLEX_CACHE_DIR names a folder; experiments, notebooks and the test suite call
`enable_compilation_cache()`.
"""

import hashlib
import importlib.metadata
import os
import pathlib
import tempfile
import threading
import warnings

import jax
import numpy as np
from jax.sharding import NamedSharding, PartitionSpec as P

from . import pytree


ENV = "HEXAFLEX_CACHE_DIR"
DEFAULT = pathlib.Path.home() / ".cache" / "hexaflex" / "jax"
_programs = None


def enable_compilation_cache(path=None) -> pathlib.Path:
    """Turns on JAX's persistent compilation cache in `path` (default: $HEXAFLEX_CACHE_DIR, else
    ~/.cache/hexaflex/jax), for every program however quick to compile; returns the folder.
    Call it before the first solve (programs compiled earlier are not written). The traced
    programs go to its subfolder `programs/`."""
    global _programs
    folder = pathlib.Path(path or os.environ.get(ENV) or DEFAULT).expanduser()
    (folder / "programs").mkdir(parents=True, exist_ok=True)
    _programs = folder / "programs"
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return folder


def program_folder():
    """The folder of the stored traced programs, or None while the caches are off."""
    return _programs


def storing() -> bool:
    """True where a call on concrete arrays may run a stored program: the caches are on, no
    package module was reloaded (`pytree.export_registry_current`) and no default device is
    set (a stored mesh program runs on the mesh)."""
    return (_programs is not None and pytree.export_registry_current()
            and jax.config.jax_default_device is None)


_STORED = {}
_STORING = threading.Lock()


def source_digest(package=None) -> str:
    """SHA-256 (hex) of every .py file of a package folder (default: `mechanism`'s), its
    subpackages' included: each file's path relative to the folder and its bytes."""
    package = pathlib.Path(__file__).resolve().parents[1] if package is None else \
        pathlib.Path(package)
    digest = hashlib.sha256()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode() + path.read_bytes())
    return digest.hexdigest()


_SOURCE_DIGEST = None
"""The package's source digest, read when the first stored program needs its key (once per
process: a file edited later does not change the keys of the programs this process traces)."""


def _source_key() -> str:
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        _SOURCE_DIGEST = source_digest()
    return _SOURCE_DIGEST


def stored(name: str, exportable, design, xs, static, *, mesh, jit, compiler_options):
    """exportable(design, xs, static) through its `jax.export` artifact in the program folder,
    read (or traced and written) once per process and signature; later calls cost a dictionary
    lookup and the compiled call.

    Args:
        name: The program's name, unique in the package (with its chunk size, say): part of the
            key, beside the static arguments, the shapes, the source and the versions.
        exportable: A `jax.jit` of the program, static argument 2 (`static`).
        design, xs: The concrete arguments; on a mesh program, the design is replicated and xs
            split along the mesh's axis "batch".
        static: Hashable static arguments.
        mesh: The device mesh the program runs on.
        jit: The jit that compiles the loaded program (the toolkit's, with its options).
        compiler_options: The options that `jit` compiles with (part of the key).
    """
    leaves, tree = jax.tree_util.tree_flatten((design, xs))
    signature = (name, static, tree, tuple(
        (a.shape, a.dtype) if hasattr(a, "dtype") else (np.shape(a), np.result_type(type(a)))
        for a in leaves))
    run = _STORED.get(signature)
    if run is None:
        with _STORING:   # threads of one process trace and write a program once
            run = _STORED.get(signature)
            if run is None:
                key = _key(signature, mesh, compiler_options)
                exported = _load_or_export(key, exportable, design, xs, static)
                shardings = {}
                if exported.nr_devices > 1:   # design replicated, xs split
                    shardings = {"in_shardings": (NamedSharding(mesh, P()),
                                                  NamedSharding(mesh, P("batch")))}
                run = _STORED[signature] = jit(exported.call, **shardings)
    return run(design, xs)


def _key(signature, mesh, compiler_options):
    name, static, tree, avals = signature
    return hashlib.sha256(repr((
        name, static, str(tree), [(shape, np.dtype(dtype).str) for shape, dtype in avals],
        jax.__version__, importlib.metadata.version("jaxlib"), np.__version__,
        jax.default_backend(), mesh.size, jax.process_count(),
        sorted(compiler_options.items()), _source_key())).encode()).hexdigest()[:40]


def _load_or_export(key, exportable, design, xs, static):
    path = _programs / f"{key}.jaxexport"
    try:
        return jax.export.deserialize(bytearray(path.read_bytes()))
    except Exception:  # noqa: BLE001 - missing or unreadable: trace it again
        pass
    exported = jax.export.export(exportable)(design, xs, static)
    part = None
    try:   # a unique temporary file renamed into place: other processes read whole files
        handle, part = tempfile.mkstemp(suffix=".part", dir=path.parent)
        with os.fdopen(handle, "wb") as file:
            file.write(exported.serialize())
        os.chmod(part, 0o644)
        os.replace(part, path)
    except OSError as error:   # a full or read-only folder: solve on, unstored
        if part is not None and os.path.exists(part):
            os.unlink(part)
        warnings.warn(f"hexaflex could not store a traced program in {path.parent}: {error}",
                      RuntimeWarning, stacklevel=4)
    return exported
