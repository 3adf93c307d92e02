import os
import pathlib


# The suite checks numbers, not speed: XLA compiles its programs with the backend's optimisation
# off and without the CPU fusion emitters, which halves compile time (measured: 32 s -> 14 s on
# a test subset, cold cache), most of the suite's time; results agree to round-off. Subprocesses
# of the tests get the same flags (TEST_XLA_FLAGS). Set before JAX's backend starts.
TEST_XLA_FLAGS = "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false"
os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + TEST_XLA_FLAGS).strip()

import jax  # noqa: E402


jax.config.update("jax_enable_x64", True)  # every check runs in float64
jax.config.update("jax_numpy_rank_promotion", "raise")

# Local runs share compiled programs through JAX's persistent cache (a gitignored folder), unless
# HEXAFLEX_CACHE_DIR names another.
import mechanism  # noqa: E402


mechanism.enable_compilation_cache(os.environ.get("HEXAFLEX_CACHE_DIR")
                                   or pathlib.Path(__file__).resolve().parents[1] / ".jax_cache")
