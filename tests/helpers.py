"""Shared test helpers: reference designs, finite differences, optional packages and FE codes
(random poses: `mechanism.analysis.workspace.random_poses`)."""

import pathlib

import numpy as np

import mechanism as mech


def reference_design(layout="a"):
    """The paper's structure (a) or (b) (Table I), as decoded in mechanism/geometry.py."""
    return mech.paper_design(layout)


def finite_difference_jvp(fn, x, dx, step=1e-6):
    """Central difference (fn(x + h dx) - fn(x - h dx)) / 2h."""
    return (np.asarray(fn(x + step * dx)) - np.asarray(fn(x - step * dx))) / (2 * step)


REQUIRE_FE = "HEXAFLEX_REQUIRE_FE"
"""Set to 1 by `.ci/run` once apt-get has installed the FE codes' system libraries (OpenSees'
libblas3/liblapack3, CalculiX's ccx): a missing FE code is then a failure, not a skip."""

REQUIRE_EXTRAS = "HEXAFLEX_REQUIRE_EXTRAS"
"""Set to 1 by `.ci/run` once pip has installed the optional extras (dev, fe, baselines, progress,
notebooks: pymoo, cma, openseespy, ipywidgets, tqdm, nbclient, ...): a missing optional package
is then a failure, not a skip."""


def _required(env: str) -> bool:
    import os

    return os.environ.get(env) == "1"


def need(available: bool, what: str, env: str = REQUIRE_EXTRAS):
    """Skips a test when `what` is missing; fails instead where the environment variable `env`
    is 1 (CI, which installed it)."""
    import pytest
    if not available:
        if _required(env):
            pytest.fail(f"{what} missing although {env}=1")
        pytest.skip(f"{what} not installed")


def need_package(name: str):
    """The imported module `name` (dotted names too), as `pytest.importorskip`, but a failure
    where HEXAFLEX_REQUIRE_EXTRAS=1 (set by `.ci/run` after installing the extras)."""
    import importlib

    try:
        return importlib.import_module(name)
    except ImportError as e:
        need(False, f"optional package {name} ({e})", REQUIRE_EXTRAS)


def need_fe_code(available: bool, what: str):
    """Skips a test when an FE code is missing; fails instead with HEXAFLEX_REQUIRE_FE=1 (set by
    `.ci/run` once it has installed the codes' system libraries; openseespy itself comes with
    the "fe" extra)."""
    need(available, what, REQUIRE_FE)


def have_fe_code(available: bool, what: str) -> bool:
    """For a test with an optional FE part: whether the code is there (False: leave that part
    out); fails where HEXAFLEX_REQUIRE_FE=1 and it is missing."""
    import pytest
    if not available and _required(REQUIRE_FE):
        pytest.fail(f"{what} missing although {REQUIRE_FE}=1")
    return available


def documented_parameters() -> dict:
    """The float parameters of a `Design` as its docstrings document them, {dotted name: size}:
    every name of `Design`'s "Attributes:" (two names may share a line), 6 numbers where its
    text begins "(6,)" (per limb), 18 where "(6, 3)" (a point per limb), 12 where "(6, 2)" (a
    number per hinge), none where it begins "Static:" (mesh sizes), the attributes
    of `Material`'s "Attributes:" where it names a `Material`, else 1. Read from the
    documentation, not from the pytree, so that the tests of the leaves check one against the
    other."""
    import re

    def attributes(doc):
        section = doc.split("Attributes:")[1]
        return re.findall(r"^ {8}(\w+(?:, \w+)*): (.*)$", section, flags=re.MULTILINE)

    out = {}
    for names, text in attributes(mech.Design.__doc__):
        for name in names.split(", "):
            if text.startswith("Static:"):
                continue
            if "`Material`" in text:
                for inner, _ in attributes(mech.Material.__doc__):
                    out[f"{name}.{inner}"] = 1
            else:
                out[name] = (18 if text.startswith("(6, 3)") else 12 if text.startswith("(6, 2)")
                             else 6 if text.startswith("(6,)")
                             else 1)
    return out


def run_experiment(module: str, *args, timeout: float = 1800) -> str:
    """Runs `python -m experiments.<module> *args` from the project root in a fresh Python, as a
    user does (the tests import no experiment), and returns its stdout; AssertionError with its
    output tail where it exits nonzero."""
    import subprocess
    import sys
    run = subprocess.run([sys.executable, "-m", f"experiments.{module}", *map(str, args)],
                         cwd=pathlib.Path(__file__).resolve().parents[1], capture_output=True,
                         text=True, timeout=timeout)
    assert run.returncode == 0, (f"experiments.{module} exited {run.returncode}:\n"
                                 f"{run.stdout[-3000:]}\n{run.stderr[-3000:]}")
    return run.stdout


def random_machine(design, seed: int, slider_offset: float = 0.02, hinge_radii: bool = True):
    """The tests' machine as built: deviations of the tolerance table (`tolerance.draw`, seed
    `seed`) made a machine by `tolerance.random_machine` (the sliders' offsets within
    +-`slider_offset` mm, each hinge's own radius), from `np.random.default_rng(seed)`."""
    rng = np.random.default_rng(seed)
    return mech.tolerance.random_machine(design, mech.tolerance.draw(1, seed=seed)[0], rng,
                                         slider_offset, hinge_radii)
