"""The solver core: result codes, the batching path, SolverConfig checks, design margins, the
frame solve's implicit derivatives, and the module boundaries.

References: result codes are checked against conditions computed independently here (strokes
from rigid IK, yield strengths from `Design`'s materials); the frame gradient against central
finite differences of separate converged solves (`mechanism.core.gradcheck`).
"""

import ast
import dataclasses
import pathlib

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import Result, gradcheck
from mechanism.analysis.workspace import random_poses
from mechanism.core.units import DEG


LOAD = mech.reference.paper_load()   # the paper's 27 N along -z (Section IV), N and N*mm
ROOT = pathlib.Path(__file__).resolve().parents[1]


def has(code, bit):
    return bool(int(code) & int(bit))


def test_describe_names_every_bit():
    assert mech.describe(0).startswith("successful")
    both = mech.describe(Result.OUTSIDE_STROKE | Result.OVER_STRESS)
    assert "stroke" in both and "yield" in both
    assert mech.describe(np.array([0, int(Result.MAX_ITERATIONS)]))[1].startswith("the iteration cap")
    for bit in Result:
        if bit:
            assert mech.describe(bit) and mech.describe(bit) != mech.describe(0), bit


def test_unreachable_pose_is_coded():
    d = mech.paper_design("b")
    r = mech.solve_inverse(d, [0.0, 0.0, 40.0, 0.0, 0.0, 0.0], load=LOAD)  # above every limb
    assert has(r.result, Result.UNREACHABLE) and not bool(r.converged)
    assert not bool(r.successful)
    assert np.all(np.isfinite(np.asarray(r.inputs)))


def test_pose_beyond_the_stroke_is_solved_and_coded():
    # Poses far out on (b): rigid IK is real but the inputs are 13 to 30 mm against +-5 mm,
    # and the hinges far above yield: the solve converges and says both.
    d = mech.paper_design("b")
    poses = mech.pose_from_degrees([[30, 0, 0, 0, 0, 0], [0, -25, 0, 0, 0, 0],
                                    [0, 0, -30, 0, 0, 0], [0, 0, 0, 28.6, 0, 0]])
    rigid, real = mech.rigid_ik(d, poses)
    assert np.all(real) and not np.any(np.all(mech.within_stroke(d, rigid), axis=1))
    r = mech.solve_inverse(d, poses, load=LOAD)
    assert bool(np.all(r.converged))
    yield_hinge = float(d.hinge_material.yield_strength)
    for k in range(4):
        assert has(r.result[k], Result.OUTSIDE_STROKE), r.describe()[k]
        assert not has(r.result[k], mech.solution.SOLVER_FAILURES)
        over = float(np.max(r.hinge_stress[k])) > yield_hinge
        assert over and has(r.result[k], Result.OVER_STRESS), (k, float(np.max(r.hinge_stress[k])))


def test_forward_beyond_the_stroke_is_coded():
    d = mech.paper_design("b")
    r = mech.solve_forward(d, np.full(6, 20.0), load=LOAD)
    assert bool(r.converged) and has(r.result, Result.OUTSIDE_STROKE)
    ok = mech.solve_forward(d, np.zeros(6), load=LOAD)
    assert int(ok.result) == 0 and bool(ok.successful)


def test_iteration_cap_of_one_is_coded():
    d = mech.paper_design("b")
    pose = mech.pose_from_degrees([0, 2, 0, 0, 0, 1])
    r = mech.solve_inverse(d, pose, load=LOAD, config=mech.SolverConfig(max_iterations=1))
    assert int(r.iterations) == 1 and not bool(r.converged)
    assert int(r.result) == int(Result.MAX_ITERATIONS)
    assert float(r.residual) > mech.SolverConfig().tol


def test_non_finite_load_inside_jit_is_coded():
    d = mech.paper_design("b")
    pose = mech.pose_from_degrees([0, 2, 0, 0, 0, 1])
    solve = jax.jit(lambda load: mech.solve_inverse(d, pose, load=load))
    r = solve(jnp.array([0.0, 0.0, jnp.nan, 0.0, 0.0, 0.0]))
    assert has(r.result, Result.NONFINITE) and not bool(r.converged)
    assert int(solve(jnp.asarray(LOAD)).result) == 0


def test_fk_codes():
    d = mech.paper_design("a")
    fk = mech.rigid_fk(d, np.full(6, 80.0))        # sliders far outside any assembly
    assert int(fk.result) & int(mech.solution.SOLVER_FAILURES)
    assert has(fk.result, Result.OUTSIDE_STROKE)
    ok = mech.rigid_fk(d, np.zeros(6))
    assert int(ok.result) == 0


@pytest.fixture(scope="module")
def batch_1000():
    # 995 poses inside the workspace and 5 outside it: beyond the stroke, beyond reach, over
    # the hinges' yield strength.
    d = mech.paper_design("b")
    poses = random_poses(d, 1000, np.random.default_rng(3), max_translation=1.5,
                         max_rotation=1.0 * DEG)
    bad = {10: [0, 0, -8, 0, 0, 0], 200: [9, 0, 0, 0, 0, 0], 450: [0, 0, 40, 0, 0, 0],
           700: [0, 0, 0, 0, 0, 28.6], 999: [0, 0, 0, 3, 3, 3]}
    for k, p in bad.items():
        poses[k] = mech.pose_from_degrees(p)
    return d, poses, sorted(bad)


@pytest.mark.slow
def test_batch_of_1000_with_5_outside(batch_1000):
    d, poses, bad = batch_1000
    r = mech.solve_inverse(d, poses, load=LOAD)
    codes = np.asarray(r.result)
    assert sorted(np.flatnonzero(codes != 0).tolist()) == bad, mech.describe(codes[bad])
    assert int(np.sum(np.asarray(r.successful))) == 995
    good = codes == 0
    assert np.all(np.isfinite(np.asarray(r.inputs)[good]))
    # independent reasons: rigid IK beyond the stroke or unreachable, or the stress over yield
    rigid, real = mech.rigid_ik(d, poses[bad])
    stress = np.asarray(r.hinge_stress)[bad].max(axis=(1, 2))
    outside = ~np.all(np.asarray(real) & np.asarray(mech.within_stroke(d, rigid)), axis=1)
    assert np.all(outside | (stress > float(d.hinge_material.yield_strength)))


@pytest.mark.slow
@pytest.mark.heavy
def test_gradient_over_the_coded_batch_is_finite(batch_1000):
    d, poses, _ = batch_1000
    objective = lambda dd: jnp.sum(mech.solve_inverse(dd, poses, load=LOAD).corrected ** 2)  # noqa: E731
    g = jax.jit(jax.grad(objective))(d)
    leaves = jax.tree_util.tree_leaves(g)
    assert all(np.all(np.isfinite(np.asarray(x))) for x in leaves)
    assert float(jnp.max(jnp.abs(g.hinge_radius))) > 0


def test_solver_config_rejects_bad_numerics():
    for kwargs, match in [({"tol": -1.0}, "tol"), ({"tol": 0.0}, "tol"),
                          ({"tol": float("nan")}, "tol"), ({"tol": float("inf")}, "tol"),
                          ({"max_iterations": 0}, "max_iterations"),
                          ({"max_backtracks": -1}, "max_backtracks"),
                          ({"nonmonotone": -1}, "nonmonotone"), ({"nonmonotone": 1.5}, "nonmonotone"),
                          ({"load_steps": 0}, "load_steps"), ({"refresh": "never"}, "refresh"),
                          ({"tangent": "secant"}, "tangent")]:
        with pytest.raises(ValueError, match=match):
            mech.SolverConfig(**kwargs)


def test_design_margins_hold_the_validation_rules():
    d = mech.paper_design("a")
    margins = jax.jit(mech.design_margins)(d)
    assert all(bool(np.all(np.asarray(m) > 0)) for m in margins.values()), margins
    # Each invalid case of tests/test_design.py, built around validation (tree_map), makes its
    # rule's margin negative or zero; validation with the same values raises.
    cases = {"hinge_radius": ("hinge_radius", -0.9), "hinge_thinner": ("hinge_radius", 5.0),
             "reach": ("strut_length", 40.0), "alpha": ("alpha", np.deg2rad(130)),
             "strokes": ("stroke_min", 6.0), "slider_tilts": ("slider_tilts", np.full(6, 1.6))}
    for rule, (field, value) in cases.items():
        bad = jax.tree_util.tree_map(lambda x: x, d)
        object.__setattr__(bad, field, jnp.asarray(value, jnp.float64))
        m = jax.jit(mech.design_margins)(bad)
        assert float(jnp.min(m[rule])) <= 0, (rule, m[rule])
        with pytest.raises(ValueError):
            dataclasses.replace(d, **{field: value})
    # differentiable: d(reach margin)/d(strut_length) = 1 (the margin is L - gap, L = 2 l_f + l_s)
    g = jax.grad(lambda dd: mech.design_margins(dd)["reach"])(d)
    assert float(g.strut_length) == pytest.approx(1.0) and float(g.hinge_length) == pytest.approx(2.0)


def test_equilibrium_carries_its_beam_model():
    d = mech.paper_design("a")
    eq = mech.solve_forward(d, np.zeros(6), load=LOAD, model=mech.PLAIN_COROTATIONAL)
    assert eq.model == mech.PLAIN_COROTATIONAL
    k_plain = np.asarray(mech.stiffness_at(d, eq))
    k_default = np.asarray(mech.stiffness_at(d, mech.solve_forward(d, np.zeros(6), load=LOAD)))
    # Euler-Bernoulli elements are stiffer in shear-dominated modes than Timoshenko ones
    assert not np.allclose(k_plain, k_default, rtol=1e-6)


def test_frame_solve_gradient_matches_finite_differences():
    # A cantilever (4 Euler-Bernoulli elements, 1 mm diameter, 100 mm) under a tip load of
    # k = 2 (EI / L^2) in the Mattiasson benchmark's large-deflection range, differentiated with
    # respect to Young's modulus and the load; reference: central finite differences of
    # separate converged solves.
    n, length, radius, nu = 4, 100.0, 0.5, 0.3
    sec = mech.section.circular(radius, nu)
    nodes = np.stack([np.linspace(0, length, n + 1), np.zeros(n + 1), np.zeros(n + 1)], axis=1)
    conn = np.stack([np.arange(n), np.arange(1, n + 1)], axis=1)
    fixed = np.zeros((n + 1, 6), bool)
    fixed[0] = True
    config = dataclasses.replace(mech.frame_solve.FRAME_CONFIG, load_steps=4, tol=1e-10)

    def tip(params):
        e, force = params
        fr = mech.frame.make_frame(nodes, conn, sec, e, e / (2 * (1 + nu)),
                                   mech.BeamModel(shear=False))
        forces = jnp.zeros((n + 1, 3)).at[-1, 2].set(-force)
        sol = mech.solve_frame(fr, fixed, forces, jnp.zeros((n + 1, 3)), config)
        return sol.state.positions[-1]

    e = 200000.0
    force = 2.0 * e * float(sec.inertia_y) / length**2
    report = gradcheck.check_gradients(tip, (jnp.asarray(e), jnp.asarray(force)))
    name, check = gradcheck.worst(report)
    assert check.error < 1e-6, (name, check)
    assert all(abs(r.ad) > 0 for r in report.values())


def _imported_private_names(path):
    tree = ast.parse(path.read_text())
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            found += [(node.module, a.name) for a in node.names if a.name.startswith("_")]
        elif isinstance(node, ast.Attribute) and node.attr.startswith("_") \
                and not node.attr.startswith("__") and isinstance(node.value, ast.Name) \
                and node.value.id in _module_aliases(tree):
            found.append((node.value.id, node.attr))
    return found


def _module_aliases(tree):
    """Names bound to project modules by `import mechanism...` or `from mechanism import x`."""
    names = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names |= {(a.asname or a.name).split(".")[0] for a in node.names
                      if a.name.split(".")[0] in ("mechanism", "optimize", "experiments")}
        elif isinstance(node, ast.ImportFrom) and node.module and \
                node.module.split(".")[0] in ("mechanism", "optimize", "experiments"):
            names |= {a.asname or a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            names |= {a.asname or a.name for a in node.names}
    return names


def test_no_private_name_crosses_a_module():
    files = sorted(p for d in ("mechanism", "optimize", "experiments", "tests")
                   for p in (ROOT / d).rglob("*.py"))
    crossing = {str(p.relative_to(ROOT)): _imported_private_names(p) for p in files}
    crossing = {k: v for k, v in crossing.items() if v}
    assert not crossing, crossing


def test_compilation_cache_is_off_on_import_and_on_when_asked(tmp_path):
    # A fresh Python: importing the library writes nothing; HEXAFLEX_CACHE_DIR turns the cache on
    # at import and the first solve writes its programs there.
    import os
    import subprocess
    import sys
    code = ("import jax, mechanism as mech\n"
            "print(jax.config.jax_compilation_cache_dir)\n"
            "mech.rigid_ik(mech.paper_design('b'), [0.0, 0.0, 1.0, 0.0, 0.0, 0.0])\n")
    env = {k: v for k, v in os.environ.items() if k != "HEXAFLEX_CACHE_DIR"}
    off = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True)
    assert off.stdout.splitlines()[-1] == "None"
    folder = tmp_path / "cache"
    on = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                        env={**env, "HEXAFLEX_CACHE_DIR": str(folder)}, check=True)
    assert on.stdout.splitlines()[-1] == str(folder)
    assert any(folder.iterdir())


@pytest.mark.slow
@pytest.mark.heavy
def test_stored_programs_match_the_traced_ones_and_survive_a_bad_file(tmp_path):
    # With the caches on, concrete calls run the program stored by jax.export; a second process
    # reads it back, and an unreadable file is traced and written again. Each process compares
    # the stored program's numbers with the traced program's (the same solve under jax.jit).
    import os
    import subprocess
    import sys
    code = ("import jax, numpy as np, mechanism as mech\n"
            "d = mech.paper_design('b'); load = mech.reference.paper_load()\n"
            "poses = np.array([[0, 0, 0, 0, 0, 0], [1.0, -0.5, 0.3, 0.01, 0.0, -0.02]])\n"
            "stored = mech.solve_inverse(d, poses, load=load)\n"
            "traced = jax.jit(lambda d, p: mech.solve_inverse(d, p, load=load))(d, poses)\n"
            "print(float(np.max(np.abs(stored.inputs - traced.inputs))),"
            " int(np.max(stored.result)), bool(np.all(stored.converged)))\n")
    folder = tmp_path / "cache"
    env = {**os.environ, "HEXAFLEX_CACHE_DIR": str(folder)}

    def run(devices=1):
        flags = env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={devices}"
        out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                             env={**env, "XLA_FLAGS": flags}, check=True).stdout.split()
        assert float(out[0]) <= 1e-12 and out[1:] == ["0", "True"], out

    run()
    stored = sorted((folder / "programs").glob("*.jaxexport"))
    assert stored
    run()   # read back
    for path in stored:
        path.write_bytes(b"not a program")
    run()   # traced again
    assert all(path.stat().st_size > 1000 for path in stored)
    run(devices=2)   # programs split over a mesh of two devices: stored, then read back
    assert len(list((folder / "programs").glob("*.jaxexport"))) > len(stored)
    run(devices=2)


_ROBUST = """
import importlib, threading, tempfile, warnings, numpy as np, jax
import mechanism as mech
from mechanism import batching, pytree
d = mech.paper_design("b")
poses = np.tile([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0]], (5, 1))
# threads on an empty folder: every one answers
results, errors = [], []
barrier = threading.Barrier(4)
def work():
    barrier.wait()
    try:
        results.append(np.asarray(mech.rigid_ik(d, poses)[0]))
    except Exception as e:
        errors.append(repr(e))
threads = [threading.Thread(target=work) for _ in range(4)]
[t.start() for t in threads]; [t.join() for t in threads]
print("threads", len(results), errors, len(list(mech.cache.program_folder().glob("*.part"))))
# a write that fails: a warning, and the answer
real = tempfile.mkstemp
tempfile.mkstemp = lambda *a, **k: (_ for _ in ()).throw(OSError(28, "No space left on device"))
with warnings.catch_warnings(record=True) as caught:
    warnings.simplefilter("always")
    out = mech.rigid_ik(d, np.zeros((100, 6)))[0]
tempfile.mkstemp = real
print("write failure", np.asarray(out).shape, [str(w.message)[:60] for w in caught])
# a reloaded module: no crash, stored programs off, answers equal
before = np.asarray(mech.solve_inverse(d, poses[0]).inputs)
importlib.reload(mech.kinematics); importlib.reload(mech.equilibrium)
after = np.asarray(mech.equilibrium.solve_inverse(d, poses[0]).inputs)
print("reload", pytree.export_registry_current(), float(np.max(np.abs(after - before))))
"""


@pytest.mark.slow
def test_stored_programs_survive_threads_a_failed_write_and_a_reload(tmp_path):
    # Four threads on an empty program folder all answer (each writes through its own temporary
    # file); a write that fails warns and the solve answers; reloading modules (autoreload)
    # neither crashes nor serves the old classes' programs (stored programs off, same answer).
    import os
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-c", _ROBUST], capture_output=True, text=True,
                         env={**os.environ, "HEXAFLEX_CACHE_DIR": str(tmp_path / "cache")},
                         check=True).stdout.splitlines()
    assert out[-3] == "threads 4 [] 0", out
    assert out[-2].startswith("write failure (100, 6) ['hexaflex could not store"), out
    assert out[-1] == "reload False 0.0", out
