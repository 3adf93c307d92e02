import os
import pathlib

# The suite compiles as users compile: XLA's default flags, plus the toolkit's own option that
# importing `mechanism` adds to XLA_FLAGS for them and for the tests alike
# (`mechanism.core.batching.XLA_FLAGS`).
import jax

# every check runs in float64: importing mechanism turns it on (its one place)
import mechanism


jax.config.update("jax_numpy_rank_promotion", "raise")

# Local runs share compiled programs through JAX's persistent cache (a gitignored folder), unless
# HEXAFLEX_CACHE_DIR names another.


mechanism.enable_compilation_cache(os.environ.get("HEXAFLEX_CACHE_DIR")
                                   or pathlib.Path(__file__).resolve().parents[1] / ".jax_cache")


def pytest_collection_modifyitems(items):
    """Every heavy check is a slow one too, so that the fast tier (-m "not slow") leaves the
    heavy tier out as the default run does."""
    import pytest

    for item in items:
        if item.get_closest_marker("heavy") and not item.get_closest_marker("slow"):
            item.add_marker(pytest.mark.slow)
