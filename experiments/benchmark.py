"""Times the compliant solves: forward, inverse and modal, single pose and batched, and the jit
compile.

Run `python -m experiments.benchmark [--out results/benchmark] [--batch 1000] [--quick]
[--seed N]` (--quick: 64 poses, 20 single solves, 8 gradient poses, one OpenSees pose, no
fresh-process latencies); writes `benchmark.json` (schema in experiments/README.md) and prints
medians and a summary table.
"""

import json
import os
import pathlib
import statistics
import subprocess
import sys
import tempfile
import time

import jax
import numpy as np

import mechanism as mech
from mechanism import fe
from mechanism.analysis.derivative_cases import objective_gradient, objective_value
from mechanism.core.progress import progress_bar

from . import cli


LOAD = mech.reference.paper_load()   # N, N*mm: the paper's 27 N along -z


def _median_ms(fn, args_list, repeats=1):
    times = []
    for args in args_list:
        for _ in range(repeats):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            times.append(1e3 * (time.perf_counter() - t0))
    return statistics.median(times)


def gradient_timing(design, poses, repeats=5, step=1e-6):
    """Times one reverse-mode gradient of sum(corrected^2) over the poses with respect to every
    float parameter of the design, against the objective itself and against central differences
    over all parameters (2 n_params objective evaluations, relative step `step`)."""
    poses = jax.numpy.asarray(poses)
    # float64 arrays throughout, as the finite differences below pass them: one compile
    design = jax.tree_util.tree_map(lambda x: np.asarray(x, np.float64), design)

    def value(d):
        return objective_value(d, poses)

    def grad(d):
        return objective_gradient(d, poses)[0]

    jax.block_until_ready((value(design), grad(design)))
    objective_ms = _median_ms(value, [(design,)], repeats)
    grad_ms = _median_ms(grad, [(design,)], repeats)
    g = grad(design)
    leaves, tree = jax.tree_util.tree_flatten(design)
    flat = np.concatenate([np.ravel(x) for x in leaves])
    sizes = np.cumsum([0] + [np.size(x) for x in leaves])

    def at(x):
        return jax.tree_util.tree_unflatten(tree, [x[a:b].reshape(np.shape(leaf)) for a, b, leaf
                                                   in zip(sizes[:-1], sizes[1:], leaves,
                                                          strict=True)])

    t0 = time.perf_counter()
    fd = np.empty(flat.size)
    for i in range(flat.size):
        h = step * max(abs(flat[i]), 1.0)
        e = np.zeros(flat.size)
        e[i] = h
        fd[i] = (float(value(at(flat + e))) - float(value(at(flat - e)))) / (2 * h)
    fd_ms = 1e3 * (time.perf_counter() - t0)
    ad = np.concatenate([np.ravel(x) for x in jax.tree_util.tree_leaves(g)])
    diff = np.abs(ad - fd) / max(np.abs(ad).max(), 1e-300)
    return {"n_params": int(flat.size), "poses": int(poses.shape[0]), "objective_ms": objective_ms,
            "grad_ms": grad_ms, "grad_over_forward": grad_ms / objective_ms, "fd_ms": fd_ms,
            "fd_speedup": fd_ms / grad_ms, "fd_step": step,
            "fd_max_rel_diff": float(diff.max())}


FIRST_CALL = {
    "inverse": "mech.solve_inverse(design, pose, load=load).inputs",
    "gradient": ("jax.grad(lambda d: jax.numpy.sum(mech.solve_inverse(d, pose, load=load)"
                 ".corrected ** 2))(design).hinge_radius"),
    "workspace": "mech.workspace_volume(design)",
}


def first_call_seconds(what, env):
    """Seconds of import (for "inverse", included) plus the first call of `what` in a fresh
    Python, with the environment `env`."""
    code = ("import time; t0 = time.perf_counter()\n"
            "import jax, numpy as np, mechanism as mech\n"
            "design = mech.paper_design('b'); pose = mech.pose_from_degrees([0, 2, 0, 0, 0, 1])\n"
            "load = mech.reference.paper_load()\n"
            "t1 = time.perf_counter()\n"
            f"jax.block_until_ready({FIRST_CALL[what]})\n"
            "t2 = time.perf_counter()\n"
            f"print({what == 'inverse'} and t2 - t0 or t2 - t1)\n")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env,
                         check=True)
    return float(run.stdout.strip().splitlines()[-1])


def first_call_latency():
    """What a new user waits for in a fresh Python (one CPU device, as on a default install):
    import plus the first compliant inverse, the first design gradient (reverse mode of
    sum(corrected^2) for one pose with respect to the whole Design), the first workspace
    volume; each in its own process, without and with a warm persistent compilation cache
    (HEXAFLEX_CACHE_DIR, warmed by one earlier process)."""
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "HEXAFLEX_CACHE_DIR")}
    out = {f"{w}_s": first_call_seconds(w, env) for w in FIRST_CALL}
    with tempfile.TemporaryDirectory() as cache:
        warm = {**env, "HEXAFLEX_CACHE_DIR": cache}
        for w in ("inverse", "gradient"):
            first_call_seconds(w, warm)
            out[f"cached_{w}_s"] = first_call_seconds(w, warm)
    return out


def arguments(argv=None):
    """The command line, the quick run's sizes filled in where not given."""
    parser = cli.parser(__doc__, "results/benchmark",
                        "64 poses, 20 singles, 8 gradient poses, 1 OpenSees pose, no first_call")
    parser.add_argument("--batch", type=int, default=None,
                        help="poses in the batched runs (default 1000; 64 quick)")
    parser.add_argument("--singles", type=int, default=None,
                        help="single-pose solves timed (default 100; 20 quick)")
    parser.add_argument("--hinge-elements", type=int, default=2)
    parser.add_argument("--strut-elements", type=int, default=1)
    parser.add_argument("--grad-poses", type=int, default=None,
                        help="poses in the gradient timing (default 64; 8 quick)")
    parser.add_argument("--opensees-poses", type=int, default=None,
                        help="poses solved in OpenSees where openseespy is installed (0: none; "
                             "default 5, 1 quick)")
    parser.add_argument("--no-first-call", action="store_true",
                        help="skip the fresh-process latency measurements (first_call)")
    args = parser.parse_args(argv)
    for name, full, quick in (("batch", 1000, 64), ("singles", 100, 20), ("grad_poses", 64, 8),
                              ("opensees_poses", 5, 1)):
        if getattr(args, name) is None:
            setattr(args, name, quick if args.quick else full)
    args.no_first_call = args.no_first_call or args.quick
    return args


def inverse_timing(design, poses, singles, batch):
    """The first inverse's compile, single and batched inverse solves (ms per pose, medians) and
    the batch's Newton iterations."""
    inverse = lambda p: mech.solve_inverse(design, p, load=LOAD).inputs  # noqa: E731
    jax.clear_caches()  # a compile even where this process has solved before (the tests)
    t0 = time.perf_counter()
    jax.block_until_ready(mech.solve_inverse(design, poses[0], load=LOAD).inputs)
    first_s = time.perf_counter() - t0
    single = _median_ms(inverse, [(p,) for p in poses[1:singles]])
    print(f"inverse: compile {first_s - single / 1e3:.1f} s, single {single:.2f} ms (median of "
          f"{singles - 1})")
    result = mech.solve_inverse(design, poses[:batch], load=LOAD)
    iterations = np.asarray(result.iterations)
    if not bool(np.all(result.converged)):
        print(f"warning: {int(np.sum(~np.asarray(result.converged)))} poses did not converge")
    print(f"inverse: Newton iterations median {np.median(iterations):.0f}, max {iterations.max()}")
    batched = _median_ms(inverse, [(poses[:batch],)], repeats=3) / batch
    print(f"inverse: batched {batched:.3f} ms per pose ({batch} poses)")
    return np.asarray(result.inputs), {
        "inverse_ms_single": single, "inverse_ms_batched": batched,
        "compile_s": first_s - single / 1e3,
        "inverse_iterations_median": float(np.median(iterations)),
        "inverse_iterations_max": int(iterations.max()),
        "inverse_all_converged": bool(np.all(result.converged))}


def forward_timing(design, inputs, singles, batch):
    """Single and batched forward solves at the inverse's inputs, ms per pose (medians)."""
    forward = lambda s: mech.solve_forward(design, s, load=LOAD).pose  # noqa: E731
    jax.block_until_ready(forward(inputs[0]))
    single = _median_ms(forward, [(s,) for s in inputs[1:singles]])
    jax.block_until_ready(forward(inputs[:batch]))
    batched = _median_ms(forward, [(inputs[:batch],)], repeats=3) / batch
    print(f"forward: single {single:.2f} ms, batched {batched:.3f} ms per pose")
    return {"forward_ms_single": single, "forward_ms_batched": batched}


def modal_timing(design, poses, singles, batch):
    """One modal solve about a solved inverse equilibrium (`modes.modes_at`, 12 modes, the
    paper's load with its 2.752 kg as a payload), single and batched, ms per pose (medians); the
    inverse solves themselves are timed by `inverse_timing`."""
    payload = 27.0 / 9.81
    eqs = [mech.solve_inverse(design, p, load=LOAD) for p in poses[1:singles]]
    batch_eq = mech.solve_inverse(design, poses[:batch], load=LOAD)

    def modal(eq):
        return mech.modes_at(design, eq, payload).frequencies_hz

    t0 = time.perf_counter()
    jax.block_until_ready(modal(eqs[0]))
    first_s = time.perf_counter() - t0
    single = _median_ms(modal, [(eq,) for eq in eqs])
    jax.block_until_ready(modal(batch_eq))
    batched = _median_ms(modal, [(batch_eq,)], repeats=3) / batch
    print(f"modes (12, about the inverse's equilibrium): compile {first_s - single / 1e3:.1f} s, "
          f"single {single:.2f} ms, batched {batched:.3f} ms per pose")
    return {"modes_ms_single": single, "modes_ms_batched": batched,
            "modes_compile_s": first_s - single / 1e3}


OPENSEES_NOTE = (
    "same poses, mesh and load; OpenSees elasticBeamColumn + Corotational (Euler-Bernoulli, "
    "linear local strain), platform as stiff corotational spokes, slider motions by Lagrange "
    "multipliers, 1 load step per FE solve (4, 16 where it fails) with Newton to a 1e-10 "
    "displacement-increment norm, each FE solve from the unloaded mesh (mechanism.verify.fe), "
    "inverse by Broyden iteration on the inputs to 1e-9 mm/rad of the target (fe.fe_inverse); "
    "max_input_diff against our solve with the same element theory (mech.PLAIN_COROTATIONAL)")


def opensees_timing(design, poses, inverse_batched_ms, progress):
    """The same inverse solves in OpenSees (`fe.fe_inverse`): ms per pose against ours batched,
    and the inputs' difference; a note alone where openseespy is not installed."""
    if not fe.opensees_available():
        note = ("openseespy not installed (or its BLAS/LAPACK libraries are missing): no "
                "OpenSees timing in this run")
        print(note)
        return {"opensees_note": note}
    if not len(poses):
        return {}
    solves = [fe.fe_inverse(fe.opensees_forward, design, p, load=LOAD)
              for p in progress_bar(poses, progress, desc="OpenSees inverse solves")]
    fe_ms = statistics.median(1e3 * f.seconds for f in solves)
    ours = np.asarray(mech.solve_inverse(design, poses, load=LOAD,
                                         model=mech.PLAIN_COROTATIONAL).inputs)
    diff = float(np.max(np.abs(np.stack([f.inputs for f in solves]) - ours)))
    print(f"OpenSees inverse: {fe_ms:.0f} ms per pose (median of {len(poses)}), speed-up over "
          f"our batched solve {fe_ms / inverse_batched_ms:.0f}x; inputs differ from ours (same "
          f"element theory) by {diff:.1e} mm")
    return {"opensees_inverse_ms": fe_ms, "speedup_vs_opensees": fe_ms / inverse_batched_ms,
            "opensees_poses": len(poses),
            "opensees_all_converged": all(f.converged for f in solves),
            "opensees_outer_iterations": [f.iterations for f in solves],
            "opensees_max_input_diff_mm": diff, "opensees_note": OPENSEES_NOTE}


def summary_table(result):
    """The run's headline figures, printed as a table."""
    r, grads = result, result["gradient"]
    table = [("inverse, single pose (median)", f"{r['inverse_ms_single']:.2f} ms"),
             (f"inverse, batched ({r['batch']} poses)",
              f"{r['inverse_ms_batched']:.3f} ms per pose"),
             ("forward, single / batched",
              f"{r['forward_ms_single']:.2f} / {r['forward_ms_batched']:.3f} ms"),
             ("modal solve (12 modes), single / batched",
              f"{r['modes_ms_single']:.2f} / {r['modes_ms_batched']:.3f} ms"),
             ("compile (first inverse)", f"{r['compile_s']:.1f} s"),
             ("Newton iterations (median, max)",
              f"{r['inverse_iterations_median']:.0f}, {r['inverse_iterations_max']}"),
             ("design gradient / objective time", f"{grads['grad_over_forward']:.2f}"),
             ("gradient against central differences: speed-up", f"{grads['fd_speedup']:.1f} x"),
             ("OpenSees inverse / ours (batched)",
              f"{r['speedup_vs_opensees']:.0f} x" if r["speedup_vs_opensees"] else "not run")]
    table += [(f"first call in a fresh Python: {k}", f"{v:.1f} s")
              for k, v in r.get("first_call", {}).items()]
    cli.summary_table(f"Summary: solve speed ({r['devices']} {r['device']} device(s))", table)


def main(argv=None):
    args = arguments(argv)
    mech.batching.use_cpu_cores()   # one device per core, where the CPU backend has not started
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    design = mech.paper_design("a", args.hinge_elements, args.strut_elements)
    config = mech.SolverConfig()
    mesh = {"elements_per_hinge": args.hinge_elements, "elements_per_strut": args.strut_elements,
            "shear": True, "tangent": config.tangent, "refresh": config.refresh, "tol": config.tol}
    print(f"mesh {mesh}, structure (a), load 27 N along -z, {jax.local_device_count()} "
          f"{jax.devices()[0].platform} device(s) (batches spread over them)")
    poses = mech.workspace.random_poses(design, max(args.batch, args.singles), args.seed)

    inputs, inverse = inverse_timing(design, poses, args.singles, args.batch)
    forward = forward_timing(design, inputs, args.singles, args.batch)
    modal = modal_timing(design, poses, args.singles, args.batch)
    grads = gradient_timing(design, poses[:args.grad_poses])
    print(f"gradient of sum(corrected^2) over {args.grad_poses} poses, {grads['n_params']} "
          f"design parameters: {grads['grad_ms']:.0f} ms against {grads['objective_ms']:.0f} ms "
          f"for the objective (ratio {grads['grad_over_forward']:.2f}); central differences "
          f"{grads['fd_ms']:.0f} ms, speed-up {grads['fd_speedup']:.1f}x "
          f"(max rel. difference {grads['fd_max_rel_diff']:.1e})")
    result = {
        "mesh": mesh, "batch": args.batch, "device": jax.devices()[0].platform,
        "devices": jax.local_device_count(), "xla_flags": os.environ.get("XLA_FLAGS", ""),
        **forward, **inverse, **modal, "opensees_inverse_ms": None, "speedup_vs_opensees": None,
        "grad_over_forward": grads["grad_over_forward"], "fd_speedup": grads["fd_speedup"],
        "n_params": grads["n_params"], "gradient": grads,
        **opensees_timing(design, poses[:args.opensees_poses], inverse["inverse_ms_batched"],
                          not args.no_progress)}
    if not args.no_first_call:
        result["first_call"] = first_call_latency()
        print("first call in a fresh Python (s): " + ", ".join(
            f"{k} {v:.1f}" for k, v in result["first_call"].items()))
    (out / "benchmark.json").write_text(json.dumps(result, indent=1))
    print(f"wrote {out / 'benchmark.json'}")
    summary_table(result)
    return result


if __name__ == "__main__":
    sys.exit(main() and 0)
