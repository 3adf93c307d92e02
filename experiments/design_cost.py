"""Where a buildable evaluation's time goes: one value-and-gradient of the optimiser's objective
(`optimize.optimizer.Problem.objective`) by part.

Run `python -m experiments.design_cost [--quick] [--repeats N] [--out results/design_cost]`.

The parts are the estimators that add one constraint group at a time to the plain problem
(`optimize.objectives.LOOP`): statics alone (the stress-limited workspace, the compliant inverse
at the checking poses, stresses, conditioning), + clearances, + the first frequency (with the
loop's modal model), every constraint (`BUILDABLE`). For each: the compile of its value-and-
gradient program (first call less a warm one), the value alone and the value with its gradient
(warm medians over `--repeats` calls at structure (b)); the reverse pass is their difference.
The added cost of a group is its row less the statics row. Then the reduced modal problem's
error against the full modal solve (`reduced_error`) on (a), (b) and the committed designs, with
and without the payload. Writes cost.json.
"""

import dataclasses
import json
import math
import sys
import time

import jax
import numpy as np

import mechanism as mech
from optimize import objectives
from optimize.optimizer import Problem
from optimize.parametrization import BUILDABLE_BOUNDS, Parametrization

from . import cli


def variants():
    """(label, estimator) of each row: the plain problem, then one constraint group at a time."""
    loop = objectives.LOOP
    dynamics = dataclasses.replace(loop, dynamics=True, payload_kg=objectives.PAYLOAD_KG)
    return (("statics (plain problem)", loop),
            ("statics + clearances", dataclasses.replace(loop, clearances=True)),
            ("statics + first frequency, full modal solve", dynamics),
            ("statics + first frequency, reduced", dataclasses.replace(dynamics,
                                                                       reduced_modes=True)),
            ("statics + first frequency, reduced, outer poses of every other ray",
             dataclasses.replace(dynamics, reduced_modes=True, modal_fractions=(0.9,),
                                 modal_stride=2)),
            ("statics + stiffness and strut stress at the poses",
             dataclasses.replace(loop, pose_stiffness=True)),
            ("statics + 12 active poses", dataclasses.replace(loop, active_poses=12)),
            ("every constraint, full modal solve (the buildable loop before)",
             dataclasses.replace(objectives.BUILDABLE, reduced_modes=False, modal_fractions=None,
                                 modal_stride=1, pose_stiffness=False, active_poses=0)),
            ("every constraint (objectives.BUILDABLE)", objectives.BUILDABLE))


DESIGNS = ("a", "b", "optimised", "buildable")
"""The designs of the reduced modal problem's error table: the paper's and the committed ones
(`optimize/data`)."""


def reduced_error(estimator=objectives.FINE):
    """The reduced modal problem's first frequency against the full one (`mechanism.compliant.modes.
    reduced_frequencies` / `modes_at` - 1) at each design's checking poses of `estimator`, with
    and without the paper's payload: {design: {payload_kg: {"max", "min", "max_limb_share"}}}."""
    from mechanism import modes
    from optimize.study import DATA

    out = {}
    for name in DESIGNS:
        d = mech.paper_design(name) if name in ("a", "b") else mech.load_design(
            DATA / f"{name}.json")
        poses = objectives.design_checking_poses(d, estimator)
        eq = mech.solve_inverse(d, poses, objectives.load_wrench())
        out[name] = {}
        for kg in (0.0, objectives.PAYLOAD_KG):
            r = modes.reduced_frequencies(d, eq, kg, n_modes=1)
            full = mech.modes_at(d, eq, kg, n_modes=1)
            rel = np.asarray(r.frequencies_hz[:, 0]) / np.asarray(full.frequencies_hz[:, 0]) - 1
            out[name][round(kg, 3)] = {"max": float(rel.max()), "min": float(rel.min()),
                                       "max_limb_share": float(np.max(r.limb_share)),
                                       "poses": int(len(poses))}
    return out


def _median_s(call, repeats):
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(call())
        times.append(time.perf_counter() - t0)
    return float(np.median(times))


def cost(estimator, repeats=3, limits=None):
    """{"compile_s", "value_s", "value_and_gradient_s", "reverse_s"} of one estimator's problem
    at (b), s (warm medians; compile = the first value-and-gradient call less a warm one)."""
    b = mech.paper_design("b")
    par = Parametrization(b, bounds=dict(BUILDABLE_BOUNDS))
    limits = limits or objectives.reference_limits()
    if not math.isfinite(limits.min_frequency):        # any positive limit: the cost is alike
        limits = limits._replace(min_frequency=70.0)
    if not math.isfinite(limits.min_pose_stiffness):
        limits = limits._replace(min_pose_stiffness=300.0)
    problem = Problem(par, limits, 1.0, estimator)
    u = par.from_design(b)
    n = len(problem.constraint_names)
    args = (u, np.zeros(n), 10.0, 0.03, 0.005)
    t0 = time.perf_counter()
    jax.block_until_ready(problem.objective(*args))
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jax.block_until_ready(problem.evaluate(u, 0.03))
    first_value = time.perf_counter() - t0
    both = _median_s(lambda: problem.objective(*args), repeats)
    value = _median_s(lambda: problem.evaluate(u, 0.03), repeats)
    return {"compile_s": first - both, "value_compile_s": first_value - value, "value_s": value,
            "value_and_gradient_s": both, "reverse_s": both - value}


def main(argv=None):
    parser = cli.parser(__doc__, "results/design_cost", "one repeat per timing")
    parser.add_argument("--repeats", type=int, default=5, help="warm calls per median")
    args = parser.parse_args(argv)
    mech.batching.use_cpu_cores()
    out = cli.start(args)
    repeats = 1 if args.quick else args.repeats
    limits = objectives.reference_limits()
    rows = {}
    for label, estimator in variants():
        rows[label] = cost(estimator, repeats, limits)
        print(f"{label}: {rows[label]}", flush=True)
    base = rows["statics (plain problem)"]["value_and_gradient_s"]
    table = [(label, r["compile_s"], r["value_s"], r["reverse_s"], r["value_and_gradient_s"],
              r["value_and_gradient_s"] / base) for label, r in rows.items()]
    cli.summary_table(f"Cost of one evaluation at (b), {len(jax.devices())} devices (s; warm "
                      f"medians of {repeats})", table,
                      header=("problem", "compile", "value", "reverse", "value+gradient",
                              "x plain"))
    errors = reduced_error(objectives.LOOP if args.quick else objectives.FINE)
    cli.summary_table("Reduced (platform-condensed) first frequency / full - 1, at the checking "
                      "poses", [(n, kg, e["min"], e["max"], e["max_limb_share"], e["poses"])
                                for n, by in errors.items() for kg, e in by.items()],
                      header=("design", "payload (kg)", "min", "max", "limb share", "poses"))
    (out / "cost.json").write_text(json.dumps({"devices": len(jax.devices()), "repeats": repeats,
                                               "rows": rows, "reduced_error": errors}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
