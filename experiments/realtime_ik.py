"""Realtime corrected IK: fits for the paper's designs, held-out errors, numpy and C rates.

Run `python -m experiments.realtime_ik [--quick] [--seed N] [--out results/realtime_ik]`.

Per design ((a), (b)): `mechanism.bench.realtime.fit` at the paper's load over the stroke-limited
workspace at orientations within +-1 deg; the error against `solve_inverse` on held-out poses
drawn uniformly in the region (max, 99.9th percentile, the worst pose and its distance to the
strokes); one-pose numpy calls per second (median of repeats, BLAS on one thread); the generated
C timed in a compiled loop (`gcc -O2`, and `-O3 -march=native` beside it). Writes cik_<design>.json,
cik_<design>.c, summary.json and errors.png (histograms of the held-out errors).
"""

import os


if __name__ == "__main__":     # run as a script: BLAS on one core (set before numpy loads it)
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    os.environ.setdefault("OMP_NUM_THREADS", "1")

import json  # noqa: E402
import shutil  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

import mechanism as mech  # noqa: E402
from mechanism import realtime  # noqa: E402

from . import cli  # noqa: E402


FULL = {"bases": realtime.BASES, "samples": 120_000, "validation": 4_000, "held_out": 10_000,
        "calls": 2_000, "repeats": 5, "c_loops": 20}
QUICK = {"bases": ((1, 4, 4, 4), (2, 4, 4, 4)), "samples": 4_000, "validation": 1_000,
         "held_out": 1_000, "calls": 500, "repeats": 3, "c_loops": 50}

_BENCH_MAIN = r"""
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
int main(int argc, char **argv)
{
    int n, loops = atoi(argv[2]), k, l, bad = 0;
    double *poses, out[6], sum = 0, t;
    struct timespec a, b, ca, cb;
    FILE *f = fopen(argv[1], "rb");
    if (!f || fread(&n, sizeof n, 1, f) != 1) return 2;
    poses = malloc(sizeof(double) * 6 * n);
    if (fread(poses, sizeof(double), 6 * (size_t)n, f) != 6 * (size_t)n) return 2;
    clock_gettime(CLOCK_MONOTONIC, &a);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &ca);
    for (l = 0; l < loops; l++)
        for (k = 0; k < n; k++) { bad += hexaflex_cik(poses + 6 * k, out) != 0; sum += out[l % 6]; }
    clock_gettime(CLOCK_MONOTONIC, &b);
    clock_gettime(CLOCK_PROCESS_CPUTIME_ID, &cb);
    t = (b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec);
    printf("%.6e %d %.17g ", t / ((double)loops * n), bad, sum);
    t = (cb.tv_sec - ca.tv_sec) + 1e-9 * (cb.tv_nsec - ca.tv_nsec);
    printf("%.6e\n", t / ((double)loops * n));
    return 0;
}
"""


def numpy_rate(cik, poses, calls, repeats):
    """Median one-pose calls per second of `cik(pose)` (in_region check included): by the wall
    clock and by the process's CPU time (the latter leaves out the time the shared core spent on
    other jobs)."""
    wall, cpu = [], []
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        for pose in poses[:calls]:
            cik(pose)
        wall.append(calls / (time.perf_counter() - t0))
        cpu.append(calls / (time.process_time() - c0))
    return statistics.median(wall), statistics.median(cpu)


def c_rate(cik, poses, loops, folder, name):
    """Seconds per evaluation of the generated C in a compiled loop, per compiler flag set
    ({flags: [wall s, CPU s]}, the best of 3 runs each), or None without gcc/cc."""
    compiler = shutil.which("gcc") or shutil.which("cc")
    if compiler is None:
        return None
    folder = folder.resolve()          # the compiler runs in it: no relative paths
    source = folder / f"cik_{name}.c"
    cik.write_c(source)
    bench = folder / f"bench_{name}.c"
    bench.write_text(f'#define _POSIX_C_SOURCE 199309L\n#include "{source.name}"\n' + _BENCH_MAIN)
    data = folder / f"poses_{name}.bin"
    data.write_bytes(np.int32(len(poses)).tobytes() + np.ascontiguousarray(poses).tobytes())
    out = {}
    for flags in ("-O2", "-O3", "-O3 -march=native"):
        exe = folder / f"bench_{name}"
        subprocess.run([compiler, "-std=c99", *flags.split(), str(bench), "-o", str(exe), "-lm"],
                       check=True, cwd=folder)
        runs = [subprocess.run([str(exe), str(data), str(loops)], check=True,
                               capture_output=True, text=True).stdout.split() for _ in range(3)]
        out[flags] = [min(float(r[0]) for r in runs), min(float(r[3]) for r in runs)]
        exe.unlink()
    data.unlink()
    bench.unlink()
    return out


def main(argv=None):
    parser = cli.parser(__doc__, "results/realtime_ik",
                        "bases (1|2 cells, degree 4), 4000 fit samples, 1000 held-out poses, "
                        "fewer timing loops")
    args = parser.parse_args(argv)
    out = cli.start(args)
    plan = QUICK if args.quick else FULL
    summary, rows, errors_of = {"plan": {k: list(v) if isinstance(v, tuple) else v
                                         for k, v in plan.items()}, "designs": {}}, [], {}
    for name in ("a", "b"):
        design = mech.paper_design(name)
        t0 = time.perf_counter()
        cik = realtime.fit(design, bases=plan["bases"], samples=plan["samples"],
                           validation=plan["validation"], seed=args.seed)
        fit_time = time.perf_counter() - t0
        cik.save(out / f"cik_{name}.json")
        errors, poses, margin, corrected = realtime.held_out(cik, design, plan["held_out"],
                                                             args.seed + 1000)
        per_pose = errors.max(axis=1)
        worst = int(np.argmax(per_pose))
        rate, cpu_rate = numpy_rate(cik, poses, plan["calls"], plan["repeats"])
        c = c_rate(cik, poses, plan["c_loops"], out, name)
        errors_of[name] = per_pose
        record = {"basis": cik.info["basis"], "terms": cik.info["terms"],
                  "tried": cik.info["tried"], "fit_time_s": fit_time,
                  "solve_time_s": cik.info["solve_time_s"],
                  "least_squares_time_s": cik.info["least_squares_time_s"],
                  "held_out": len(poses), "max_error_mm": float(per_pose.max()),
                  "p999_error_mm": float(np.quantile(per_pose, 0.999)),
                  "median_error_mm": float(np.median(per_pose)),
                  "worst_pose": poses[worst].tolist(), "worst_limb": int(np.argmax(errors[worst])),
                  "worst_stroke_margin_mm": float(margin[worst]),
                  "max_corrected_mm": float(np.max(np.abs(corrected))),
                  "box_lower": cik.arrays["lower"].tolist(),
                  "box_upper": cik.arrays["upper"].tolist(),
                  "numpy_calls_per_s": rate, "numpy_calls_per_cpu_s": cpu_rate,
                  "c_seconds_per_evaluation_wall_cpu": c}
        summary["designs"][name] = record
        b = record["basis"]
        rows += [(f"({name}) cells^3, degrees t/r/total, terms",
                  f"{b['cells']}, {b['translation']}/{b['rotation']}/{b['total']}, "
                  f"{record['terms']}"),
                 (f"({name}) max error nm", 1e6 * record["max_error_mm"]),
                 (f"({name}) p99.9 error nm", 1e6 * record["p999_error_mm"]),
                 (f"({name}) worst: stroke margin mm", record["worst_stroke_margin_mm"]),
                 (f"({name}) worst pose [mm, deg]",
                  str(np.round(mech.pose_to_degrees(poses[worst]), 3).tolist())),
                 (f"({name}) numpy kHz (median; wall / CPU time)",
                  f"{rate / 1e3:.2f} / {cpu_rate / 1e3:.2f}"),
                 (f"({name}) fit s (solves + lstsq)",
                  f"{fit_time:.1f} ({cik.info['solve_time_s']:.1f} + "
                  f"{cik.info['least_squares_time_s']:.1f})")]
        if c is not None:
            rows += [(f"({name}) C MHz {flags} (wall / CPU)", f"{1e-6 / s[0]:.3f} / "
                      f"{1e-6 / s[1]:.3f}") for flags, s in c.items()]
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    fig = Figure(figsize=(8, 3.5))
    for k, (name, e) in enumerate(errors_of.items()):
        ax = fig.add_subplot(1, 2, k + 1)
        ax.hist(1e6 * e, bins=60, log=True)
        ax.set_xlabel("max over limbs |cik - solve_inverse|, nm")
        ax.set_title(f"({name}) {len(e)} held-out poses")
    fig.tight_layout()
    fig.savefig(out / "errors.png", dpi=120)
    cli.summary_table("realtime_ik" + (" (quick)" if args.quick else ""), rows)


if __name__ == "__main__":
    main()
