"""The stored programs (`cache.stored`, run by `batching`): jax.export artifacts under
`<cache dir>/programs/`, keyed by the program's name, the toolkit's source, the JAX version, the
devices, the shapes, the static arguments and the chunk size. A key that changes must never run
a program stored under the old one.

How the tests see which program ran: an artifact is planted under the old key that answers
wrongly (the stored program itself, re-exported with every output shifted), and a call that
should not read it must still give the traced program's answer (the same call with the stored
programs off: `jax.jit` of the same code). A control shows each time that a call under the old
key does run the planted artifact, so that each check can fail. The source edit is also made for
real: a copy of the package, edited, in a fresh Python.

Each test works in its own program folder (tmp_path) with an empty table of loaded programs, and
monkeypatch restores the suite's folder and table (tests/conftest.py turns the caches on) after it.
"""

import json
import os
import pathlib
import shutil
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import batching, cache
from mechanism.kinematics import FK_CONFIG, ik_one


DESIGN = mech.paper_design("b")
POSES = np.array([[0.2 * k - 1.0, 0.1 * k, 0.05 * k - 0.4, 0.002 * k, -0.001 * k, 0.003]
                  for k in range(20)])   # 20 poses: rigid IK's bucket of 64 (chunk 64)
ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """An empty program folder and table of loaded programs for this test; the suite's own are
    put back afterwards (monkeypatch)."""
    programs = tmp_path / "programs"
    programs.mkdir()
    monkeypatch.setattr(cache, "_programs", programs)
    monkeypatch.setattr(cache, "_STORED", {})
    return programs


def _forget(monkeypatch):
    """A new process's empty table of loaded programs (the folder stays)."""
    monkeypatch.setattr(cache, "_STORED", {})


def _traced(monkeypatch, call):
    """`call()` with the stored programs off: the jitted program traced from the code in hand."""
    with monkeypatch.context() as m:
        m.setattr(cache, "_programs", None)
        return call()


def _spoil(a):
    a = jnp.asarray(a)
    if a.dtype == jnp.bool_:
        return ~a
    return a + jnp.ones((), a.dtype)


def _plant_wrong(path):
    """Overwrites the artifact at `path` with the same program whose every output is shifted
    (floats and ints + 1, flags negated): same signature, wrong answers."""
    real = jax.export.deserialize(bytearray(path.read_bytes()))
    args, kwargs = jax.tree_util.tree_unflatten(
        real.in_tree, [jax.ShapeDtypeStruct(a.shape, a.dtype) for a in real.in_avals])
    wrong = jax.jit(lambda *a, **k: jax.tree_util.tree_map(_spoil, real.call(*a, **k)))
    path.write_bytes(jax.export.export(wrong)(*args, **kwargs).serialize())


def _same(a, b):
    return all(np.array_equal(np.asarray(x), np.asarray(y)) if np.asarray(x).dtype == bool
               else np.allclose(x, y, rtol=0, atol=1e-12)
               for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b),
                               strict=True))


def _ik():
    return mech.rigid_ik(DESIGN, POSES)


INPUTS = 0.5 * np.sin(np.arange(120.0)).reshape(20, 6)   # slider inputs, mm (inside the strokes)


def _fk(config):
    return lambda: mech.rigid_fk(DESIGN, INPUTS, config=config)


def _ik_in_chunks_of_16():
    # the library's rigid IK (same one-pose function, same name) in chunks of 16: 20 poses pad
    # to 64 either way (16 * 4 = 64 * 1), so the arguments' shapes match and only the chunk differs
    run = batching.batched(ik_one, "kinematics.rigid_ik", 16)
    return run(DESIGN, (POSES,))[:2]


# Each case: the first call, the change (applied with monkeypatch), and the call after it. The
# source case sets the digest an edited package would have (an edit made for real is the next
# test); the JAX version is the string the key reads; the static argument is rigid FK's
# SolverConfig (the same shapes, another program); the chunk size is the library's rigid IK
# batched in chunks of 16 instead of 64.
CASES = {
    "source": (_ik, lambda m: m.setattr(cache, "_SOURCE_DIGEST", "an edited source"), _ik),
    "jax_version": (_ik, lambda m: m.setattr(jax, "__version__", jax.__version__ + ".post1"),
                    _ik),
    "static_argument": (_fk(FK_CONFIG), lambda m: None,
                        _fk(mech.SolverConfig(tol=1e-9, max_iterations=50, refresh="always"))),
    "chunk_size": (_ik, lambda m: None, _ik_in_chunks_of_16),
}


@pytest.mark.parametrize("case", CASES)
def test_a_changed_key_never_runs_the_old_program(case, folder, monkeypatch):
    # Reference: the same call with the stored programs off (traced from the code in hand); the
    # planted artifact's answers differ from it in every output.
    first, change, second = CASES[case]
    expected = _traced(monkeypatch, second)
    answer = first()
    stored = sorted(folder.glob("*.jaxexport"))
    assert len(stored) == 1, stored
    _plant_wrong(stored[0])
    # control: a new process with the same key runs the planted program (the check has teeth)
    _forget(monkeypatch)
    assert not _same(first(), answer)
    # the key changes: a second artifact is written and the planted one is not run
    change(monkeypatch)
    _forget(monkeypatch)
    assert _same(second(), expected)
    assert len(list(folder.glob("*.jaxexport"))) == 2


# The edit: rigid IK's one-pose function in kinematics.py made to answer 1 mm more on every input.
EDIT = ("return jnp.where(real, small, -b), real, disc",
        "return jnp.where(real, small, -b) + 1.0, real, disc")
_RIGID_IK = """
import json, sys, numpy as np, mechanism as mech
inputs, real = mech.rigid_ik(mech.paper_design("b"), np.array(json.loads(sys.argv[1])))
print(mech.__file__, json.dumps(np.asarray(inputs).tolist()))
"""


def test_an_edited_source_never_runs_the_old_program(folder, tmp_path, monkeypatch):
    # A real edit of the source, in fresh Pythons importing a copy of the package and sharing one
    # program folder. Reference: the edit itself (+1 mm on every input, by hand) on the answer
    # of the same call with the stored programs off.
    answer = np.asarray(_traced(monkeypatch, _ik)[0])
    copy = tmp_path / "copy"
    shutil.copytree(ROOT / "mechanism", copy / "mechanism",
                    ignore=shutil.ignore_patterns("__pycache__"))

    def run():
        out = subprocess.run([sys.executable, "-c", _RIGID_IK, json.dumps(POSES.tolist())],
                             cwd=copy, capture_output=True, text=True, check=True,
                             env={**os.environ, cache.ENV: str(folder.parent)})
        module, inputs = out.stdout.splitlines()[-1].split(" ", 1)
        assert pathlib.Path(module).is_relative_to(copy), module
        return np.array(json.loads(inputs))

    np.testing.assert_allclose(run(), answer, rtol=0, atol=1e-12)   # stores its program
    (stored,) = folder.glob("*.jaxexport")
    # control: a second process with the same source has the same key: it reads, writes none
    np.testing.assert_allclose(run(), answer, rtol=0, atol=1e-12)
    assert list(folder.glob("*.jaxexport")) == [stored]
    path = copy / "mechanism" / "kinematics.py"
    assert path.read_text().count(EDIT[0]) == 1
    path.write_text(path.read_text().replace(*EDIT))
    np.testing.assert_allclose(run(), answer + 1.0, rtol=0, atol=1e-12)
    assert len(list(folder.glob("*.jaxexport"))) == 2
