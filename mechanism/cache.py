"""JAX's persistent compilation cache, offered to users as one call (off unless asked for).

A fresh Python spends most of its first solve compiling; with the cache on, a later process
loads the compiled programs from disk instead (measured in `experiments.benchmark`, key
`first_call`). A library does not write to the disk unasked: importing `mechanism` turns the cache
on only where the environment variable HEXAFLEX_CACHE_DIR names a folder; experiments, notebooks
and the test suite call `enable_compilation_cache()`.
"""

import os
import pathlib

import jax


ENV = "HEXAFLEX_CACHE_DIR"
DEFAULT = pathlib.Path.home() / ".cache" / "hexaflex" / "jax"


def enable_compilation_cache(path=None) -> pathlib.Path:
    """Turns on JAX's persistent compilation cache in `path` (default: $HEXAFLEX_CACHE_DIR, else
    ~/.cache/hexaflex/jax), for every program however quick to compile; returns the folder.
    Call it before the first solve (programs compiled earlier are not written)."""
    folder = pathlib.Path(path or os.environ.get(ENV) or DEFAULT).expanduser()
    folder.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)
    return folder
