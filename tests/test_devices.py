"""Several devices: batches split over a mesh of two forced host devices (`batching`), and the
optimiser on one and two devices.

The device count is fixed when JAX's backend starts, so the two-device side runs in a fresh
Python (XLA_FLAGS=--xla_force_host_platform_device_count=2; the optimiser's script and
`entry_points.py` make their devices with `batching.use_cpu_cores`) and this process (one
device) or another fresh one is the other side. Reference: how a batch is split over devices,
padded to buckets or cut into bucket calls is bookkeeping; a pose's answer and the derivatives
of a sum over poses do not depend on it.
"""

import json
import os
import pathlib
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism.analysis.workspace import random_poses
from mechanism.core.units import DEG


LOAD = np.array([0.0, 0.0, -27.0, 0.0, 0.0, 500.0])   # N, N*mm: the paper's 27 N and a moment
HERE = pathlib.Path(__file__).resolve().parent


def float_design():
    """The paper's structure (b) with float64 array leaves (one compiled program for both sides)."""
    return jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), mech.paper_design("b"))


@jax.jit
@jax.grad
def objective_gradient(design, poses):
    """d/d(design) of sum_k |corrected_k|^2 (mm^2) over the poses, every float design field."""
    return jnp.sum(mech.solve_inverse(design, poses, load=LOAD).corrected ** 2)


_TWO_DEVICES = """
import json, sys
import numpy as np, jax, mechanism as mech
from mechanism import batching
sys.path.insert(0, sys.argv[1])
from test_devices import LOAD, float_design, objective_gradient
assert jax.device_count() == 2 and batching.device_mesh().size == 2, jax.devices()
data = json.loads(sys.stdin.read())
design = float_design()
# (a) the gradient over a batch split over both devices
grad = objective_gradient(design, np.array(data["grad_poses"]))
# (b) a batch larger than the largest bucket, and the same poses in batches of at most 256
poses = np.array(data["many_poses"])
whole = mech.solve_inverse(design, poses, load=LOAD)
parts = [mech.solve_inverse(design, poses[k:k + 256], load=LOAD) for k in range(0, len(poses), 256)]
fields = ("inputs", "corrected", "hinge_stress", "strut_stress", "residual", "iterations", "result")
diff = {f: float(np.max(np.abs(np.asarray(getattr(whole, f))
                               - np.concatenate([np.asarray(getattr(p, f)) for p in parts]))))
        for f in fields}
print(json.dumps({"grad": [np.asarray(g).tolist() for g in jax.tree_util.tree_leaves(grad)],
                  "largest": batching.bucket_size(10 ** 9), "diff": diff,
                  "converged": int(np.sum(whole.converged))}))
"""


@pytest.fixture(scope="module")
def two_devices():
    """One fresh Python on two devices for every check here; its answers as a dict."""
    design = float_design()
    rng = np.random.default_rng(3)
    data = {"grad_poses": random_poses(design, 12, rng).tolist(),   # 8 on a device, 4 on the other
            "many_poses": random_poses(design, 1030, rng, 1.0, 1.0 * DEG).tolist()}
    flags = os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
    # the suite's persistent caches (conftest), so that a warm run does not compile again
    env = {**os.environ, "XLA_FLAGS": flags,
           mech.cache.ENV: str(jax.config.jax_compilation_cache_dir)}
    out = subprocess.run([sys.executable, "-c", _TWO_DEVICES, str(HERE)], input=json.dumps(data),
                         capture_output=True, text=True, env=env, check=True)
    return data, json.loads(out.stdout.splitlines()[-1])


@pytest.mark.slow
@pytest.mark.heavy
def test_gradient_through_a_split_batch_equals_one_devices(two_devices):
    # 12 poses: 8 on the first device and 4 (padded with 4 copies) on the second, against this
    # process's single device (one program, padded to 32). Every design field is compared as the
    # derivative with respect to a relative change of the parameter (g_i * max(|x_i|, 1 unit),
    # mm^2: one scale for mm, rad and MPa), against the largest such component. Tolerance 1e-11:
    # the corrected inputs are mm-sized inputs minus mm-sized rigid inputs, and float64 round-off
    # leaves this gradient reproducible to about 1e-12 on one device (the same 12 poses in one
    # batch or as 8 + 4 differ by up to 9e-13 here, 2.9e-12 of a field's own size), so 1e-12 per
    # field is below its floor; a device's share lost or counted twice is an O(1) change.
    data, two = two_devices
    design = float_design()
    gradient = objective_gradient(design, np.array(data["grad_poses"]))
    assert np.max(np.abs(gradient.hinge_radius)) > 0      # the load bends the hinges
    scale = [np.maximum(np.abs(np.asarray(x)), 1.0) for x in jax.tree_util.tree_leaves(design)]
    one = [s * np.asarray(g) for s, g in zip(scale, jax.tree_util.tree_leaves(gradient),
                                            strict=True)]
    split = [s * np.array(g) for s, g in zip(scale, two["grad"], strict=True)]
    size = max(np.max(np.abs(g)) for g in one)
    assert all(np.all(np.isfinite(g)) for g in one)
    worst = max(np.max(np.abs(a - b)) for a, b in zip(one, split, strict=True))
    assert worst <= 1e-11 * size, (worst, size)


@pytest.mark.slow
@pytest.mark.heavy
def test_a_batch_larger_than_the_largest_bucket(two_devices):
    # 1030 poses on two devices: the largest bucket holds 8 * 2 * 64 = 1024 (batching.CHUNK,
    # BUCKETS), so they run as two calls of 1024 (the second 6 poses and 1018 copies); the same
    # poses in batches of 256 and one of 6 (buckets of 256 and 16, other programs) give the same
    # answers, pose by pose.
    data, two = two_devices
    assert two["largest"] == 1024 and len(data["many_poses"]) > two["largest"]
    assert two["converged"] == len(data["many_poses"])
    for field, d in two["diff"].items():
        assert d <= 1e-12, (field, d)


# A user's script or notebook cell: no XLA or hexaflex environment variables, the devices made
# by the library's own call, the suite's cache passed as an argument.
_OPTIMISE = """
import json, sys
import numpy as np
import mechanism as mech
assert mech.batching.use_cpu_cores(int(sys.argv[1]))
mech.enable_compilation_cache(sys.argv[2])
import jax
from optimize import objectives
from optimize.optimizer import Problem, Settings, optimize
from optimize.parametrization import Parametrization
b = mech.paper_design("b")
par = Parametrization(b)
m = objectives.evaluate(b)
problem = Problem(par, objectives.reference_limits(), float(m.workspace))
u0, eps = par.from_design(b), float(m.smooth_max_correction)
out = {"devices": jax.device_count(), "mesh": mech.batching.device_mesh().size}
lam = np.zeros(len(problem.constraint_names))
designs = [u0, u0 + 0.2 * np.sin(np.arange(len(u0)))]
out["objective"] = [[float(v), np.asarray(g).tolist()]
                    for v, g, _ in (problem.objective(u, lam, 10.0, eps, 0.005) for u in designs)]
for method in ("lbfgs", "adam"):
    runs = [optimize(problem, u0, eps, Settings(method=method, outer=1, inner_steps=steps),
                     progress=False) for steps in (1, 3)]
    out[method] = [{"u": r.last_u.tolist(), "moved": float(np.max(np.abs(r.last_u - u0))),
                    "values": [h["value"] for h in r.history], "evaluations": r.evaluations,
                    "rejected": [h["rejected"] for h in r.history]} for r in runs]
print(json.dumps(out))
"""


def _optimise_on(devices):
    env = {k: v for k, v in os.environ.items()
           if not k.startswith("HEXAFLEX_") or k.startswith("HEXAFLEX_REQUIRE")}
    env["XLA_FLAGS"] = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                                if "device_count" not in f)
    out = subprocess.run([sys.executable, "-c", _OPTIMISE, str(devices),
                          str(jax.config.jax_compilation_cache_dir)],
                         capture_output=True, text=True, env=env, cwd=HERE.parent)
    assert out.returncode == 0, out.stderr[-3000:]
    return json.loads(out.stdout.splitlines()[-1])


@pytest.mark.slow
@pytest.mark.heavy
def test_lbfgs_and_adam_on_two_devices_as_on_one():
    # The optimiser's loop runs on the host and calls one compiled program per evaluation, so a
    # process with two devices (the solves split over both) runs L-BFGS and Adam, and each
    # lowers its objective within 3 steps. Reference: one device's run of the same script. The
    # program gives the same augmented Lagrangian and gradient at two designs (the split changes
    # only the order of float64 sums: 1e-9 relative), so Adam's first step, which reads the
    # gradient alone, is the same step. Line searches are not compared step by step: their
    # trial designs reach solves at the edge of convergence, where round-off decides (measured:
    # the first L-BFGS step took 6 evaluations on one device and 5 on two, and one device
    # rejected Adam's third step, whose solve failed there, where two devices took it).
    one, two = _optimise_on(1), _optimise_on(2)
    assert (one["devices"], one["mesh"], two["devices"], two["mesh"]) == (1, 1, 2, 2)
    for (v1, g1), (v2, g2) in zip(one["objective"], two["objective"], strict=True):
        assert np.isfinite(v1) and np.linalg.norm(g1) > 0
        np.testing.assert_allclose(v2, v1, rtol=1e-9)
        np.testing.assert_allclose(g2, g1, rtol=0, atol=1e-9 * np.max(np.abs(g1)))
    first_1, first_2 = one["adam"][0], two["adam"][0]
    assert first_1["moved"] > 1e-3 and first_1["evaluations"] == first_2["evaluations"]
    np.testing.assert_allclose(first_2["u"], first_1["u"], rtol=0, atol=1e-9)
    for side in (one, two):
        for method in ("lbfgs", "adam"):
            run = side[method][1]
            values = np.array(run["values"], float)   # at each step's start; inf: rejected
            assert len(values) == 3 and np.min(values[1:]) < values[0], method
            assert np.all(np.isfinite(run["u"])) and run["moved"] > 1e-3, method


ENTRY_POINTS = HERE / "entry_points.py"


def run_entry_points(devices, sizes, gradients, out, timeout):
    """`entry_points.py` in a fresh Python on `devices` CPU devices (a user's environment: no
    XLA flags of the suite's; the suite's compilation cache); fails naming the entry point that
    hung (no answer within `timeout` s) or ended the process (XLA's abort of a stuck
    collective), and returns the lines it printed."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env[mech.cache.ENV] = str(jax.config.jax_compilation_cache_dir)
    command = [sys.executable, str(ENTRY_POINTS), str(devices), *map(str, sizes), "--out",
               str(out)] + (["--gradients", str(gradients)] if gradients else [])

    def last_started(stdout):
        started = [line.split(maxsplit=1)[1] for line in (stdout or "").splitlines()
                   if line.startswith("start ")]
        return started[-1] if started else "the start-up (no entry point began)"

    try:
        done = subprocess.run(command, capture_output=True, text=True, env=env,
                              timeout=timeout, cwd=HERE.parent)
    except subprocess.TimeoutExpired as error:
        stdout = error.stdout.decode() if isinstance(error.stdout, bytes) else error.stdout
        pytest.fail(f"{devices} device(s): {last_started(stdout)} did not return within "
                    f"{timeout} s (a hang)")
    if done.returncode != 0:
        pytest.fail(f"{devices} device(s): {last_started(done.stdout)} ended the process with "
                    f"status {done.returncode}:\n{done.stderr[-2000:]}")
    assert done.stdout.splitlines()[-1] == "finished", done.stdout[-2000:]
    print(f"{devices} device(s):\n{done.stdout}")   # each call's seconds (pytest -s shows them)
    return done.stdout.splitlines()


@pytest.mark.slow
def test_entry_points_past_the_largest_bucket_on_two_devices(tmp_path):
    # The default tier's sibling of the heavy check below: every batched entry point at 1030
    # poses (two bucket calls, batching.BUCKETS) on two devices returns, without gradients.
    lines = run_entry_points(2, [1030], None, tmp_path / "two.npz", timeout=900)
    assert sum(line.startswith("done ") for line in lines) == 9
    data = np.load(tmp_path / "two.npz")
    assert np.all(data["converged_1030"])


@pytest.mark.slow
@pytest.mark.heavy
def test_entry_points_at_large_batches(tmp_path):
    # Each batched entry point at 1030 poses (past the largest bucket on 2 devices, 8 * 2 * 64 =
    # 1024: two bucket calls) on 2 CPU devices, and a design gradient through each at 1030: none
    # hangs or aborts (the modal solve of 1000 poses on 2 devices aborted before batching kept
    # sharded arrays out of every program it runs but the collective-free bucket programs), every
    # pose converges, every value is finite and the hinge-radius gradients are not zero. That a
    # split batch gives one device's numbers is `test_a_batch_larger_than_the_largest_bucket`'s
    # and `test_gradient_through_a_split_batch_equals_one_devices`' (the same program path; a
    # one-device leg here at 1030 took some 300 s of the heavy tier, compiling every entry point
    # and its gradient again for one device, and 4100 poses took most of its 1245 s in CI).
    two = run_entry_points(2, [1030], 1030, tmp_path / "two.npz", timeout=1500)
    assert sum(line.startswith("done ") for line in two) == 9 + 8
    large = dict(np.load(tmp_path / "two.npz"))
    assert np.all(large["converged_1030"])
    for key, value in large.items():
        finite = np.mean(np.isfinite(np.asarray(value, float)))
        assert finite > 0.5 if key.startswith("frequency_map") else finite == 1.0, key
    for key in (k for k in large if k.startswith("hinge_radius_")):
        assert np.all(np.asarray(large[key]) != 0), key
