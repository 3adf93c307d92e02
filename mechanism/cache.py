"""The persistent caches, offered to users as one call (off unless asked for).

A fresh Python spends its first solve tracing and compiling. With the caches on, a later process
loads both from disk instead (measured in `experiments.benchmark`, key `first_call`): JAX's
persistent compilation cache holds the compiled executables, and `programs/` beside it the
solves' traced programs (`jax.export` artifacts, written and read by `batching` for calls on
concrete arrays; keyed by the toolkit's source, JAX's version, the devices, the shapes and the
static arguments, so an edit or an upgrade writes new ones). A library does not write to the
disk unasked: importing `mechanism` turns the caches on only where the environment variable
HEXAFLEX_CACHE_DIR names a folder; experiments, notebooks and the test suite call
`enable_compilation_cache()`.
"""

import os
import pathlib

import jax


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
