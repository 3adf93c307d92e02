"""Buildable designs: clearances checked by fcl, the first resonance, the error budget, a solid.

Run `python -m experiments.buildable [--quick] [--seed N] [--out results/buildable]
[--design FILE ...]`.

For (a), (b), the committed optimised design (`optimize.study`) and any design files given:
1. Clearances (`mechanism.analysis.clearance`) at home and at the loop estimator's checking poses of
the
   design's own stress-limited workspace (the compliant inverse under the paper's 27 N): each
   clearance's least value and where, and python-fcl's distances of the same parts at every
   pose (`mechanism.analysis.collision`): the smooth clearances must never lie above fcl's.
2. The first resonance with the paper's payload (2.752 kg, its weight the load) at those poses:
   the exact minimum (`mechanism.compliant.modes.modes_at`) against (b)'s.
3. The error budget (`mechanism.bench.tolerance`, the default tolerance table) at those poses: RMS
and
   99th percentile of the position and rotation errors per pose and over the workspace, the
   tolerances' shares; Monte Carlo over 1000 machines (quick: 200) at 8 of the poses against it.
4. The solid model at home as STL (`mechanism.export_geometry`).

Writes summary.json, clearances.json, error_budget.json, error_budget.png and designs/*.stl; see
experiments/README.md. Exits with status 1 where a smooth clearance lies above fcl's distance
or Monte Carlo's RMS differs from the first order's by more than 10 %.
"""

import json
import time

import jax
import numpy as np
from matplotlib.figure import Figure

import mechanism as mech
from mechanism import clearance, collision, modes, tolerance
from mechanism.core.progress import progress_bar
from optimize import objectives
from optimize.study import committed_study

from . import cli


FULL = {"machines": 1000, "mc_poses": 8}
QUICK = {"machines": 200, "mc_poses": 8}
MC_BAR = 0.10

_EQ_CLEARANCES = jax.jit(clearance.equilibrium_clearances)
_PAIRS = jax.jit(jax.vmap(clearance.pair_clearances, in_axes=(None, 0, 0, 0)))


def clearance_check(design, poses, eq):
    """Clearances at the poses' equilibria (exact and smooth minima), fcl's distances of the
    same parts, and whether ours never lie above fcl's."""
    home = clearance.check_clearances(design)
    exact = _EQ_CLEARANCES(design, eq)
    nodes = np.asarray(clearance.limb_nodes(design, eq))
    pairs = _PAIRS(design, nodes, eq.centre, eq.rotation)
    smooth = objectives.clearance_at(design, eq)
    radii = np.asarray(clearance.element_radii(design))
    limb_fcl, platform_fcl = (np.array(x) for x in zip(*(
        collision.limb_distances(design, nodes[k], eq.centre[k], eq.rotation[k], radii)
        for k in range(len(poses)))))
    carriage_fcl = collision.swept_carriage_distances(design)
    conservative = (collision.never_above(pairs["limb_limb"], limb_fcl)
                    and collision.never_above(pairs["limb_platform"], platform_fcl)
                    and collision.never_above(float(smooth[0]), limb_fcl.min())
                    and collision.never_above(float(smooth[1]), platform_fcl.min())
                    and collision.never_above(clearance.carriage_gaps(design), carriage_fcl))
    least = {name: float(np.min(np.asarray(getattr(exact, name)))) for name in clearance.FIELDS}
    worst = {name: int(np.argmin(np.asarray(getattr(exact, name)))) for name in clearance.FIELDS}
    return {"home_mm": home._asdict(), "least_mm": least, "worst_pose_index": worst,
            "smooth_mm": dict(zip(clearance.FIELDS, np.asarray(smooth).tolist(), strict=True)),
            "fcl_least_limb_limb_mm": float(limb_fcl.min()),
            "fcl_least_limb_platform_mm": float(platform_fcl.min()),
            "fcl_least_carriage_mm": float(carriage_fcl.min()),
            "fcl_contacts": int(np.sum(~np.isfinite(limb_fcl))
                                + np.sum(~np.isfinite(platform_fcl))),
            "never_above_fcl": bool(conservative)}


def resonance(design, eq):
    m = modes.modes_at(design, eq, objectives.PAYLOAD_KG, n_modes=2)
    f = np.asarray(m.frequencies_hz)[:, 0]
    return {"min_first_hz": float(f.min()), "median_first_hz": float(np.median(f)),
            "worst_pose_index": int(np.argmin(f)), "converged": bool(np.all(m.converged))}


def budget(design, poses, load, machines, mc_poses, seed):
    eb = tolerance.error_budget(design, poses, load)
    pick = np.linspace(0, len(poses) - 1, mc_poses).round().astype(int)
    mc = tolerance.monte_carlo(design, poses[pick], load, n_machines=machines, seed=seed,
                               inputs=eb.inputs[pick])
    ratio = mc.rms_position / eb.rms_position[pick]
    return eb, {
        "rms_position_um": {"median": float(np.median(eb.rms_position) * 1e3),
                            "max": float(np.max(eb.rms_position) * 1e3)},
        "p99_position_um": {"median": float(np.median(eb.p99_position) * 1e3),
                            "max": float(np.max(eb.p99_position) * 1e3)},
        "rms_rotation_urad": {"median": float(np.median(eb.rms_rotation) * 1e6),
                              "max": float(np.max(eb.rms_rotation) * 1e6)},
        "p99_rotation_urad": {"median": float(np.median(eb.p99_rotation) * 1e6),
                              "max": float(np.max(eb.p99_rotation) * 1e6)},
        "position_share": {k: float(np.mean(v)) for k, v in eb.position_share.items()},
        "monte_carlo": {"machines": machines, "poses": pick.tolist(),
                        "rms_position_ratio_mc_over_first_order": [float(ratio.min()),
                                                                   float(ratio.max())],
                        "rms_rotation_ratio_mc_over_first_order": [
                            float((mc.rms_rotation / eb.rms_rotation[pick]).min()),
                            float((mc.rms_rotation / eb.rms_rotation[pick]).max())],
                        "p99_position_um": (mc.p99_position * 1e3).tolist(),
                        "max_closure_mm": mc.max_closure, "converged": mc.converged}}


def plot_budgets(budgets, path):
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax1, ax2 = fig.subplots(1, 2)
    for name, eb in budgets.items():
        order = np.argsort(eb.rms_position)
        ax1.plot(eb.rms_position[order] * 1e3, label=f"{name} RMS")
        ax1.plot(eb.p99_position[order] * 1e3, "--", color=ax1.lines[-1].get_color(),
                 label=f"{name} 99 %")
        ax2.plot(np.sort(eb.rms_rotation) * 1e6, label=name)
    ax1.set(xlabel="checking pose (sorted)", ylabel="position error (um)",
            title="as-built position error, default tolerances")
    ax2.set(xlabel="checking pose (sorted)", ylabel="RMS rotation error (urad)",
            title="as-built rotation error")
    ax1.legend(fontsize=7)
    ax2.legend(fontsize=7)
    fig.savefig(path, dpi=120)


def main(argv=None):
    p = cli.parser(__doc__, "results/buildable", "200 Monte Carlo machines (against 1000)")
    p.add_argument("--design", action="append", default=[], help="a design file to add")
    args = p.parse_args(argv)
    out = cli.start(args)
    cfg = QUICK if args.quick else FULL
    designs = {"(a)": mech.paper_design("a"), "(b)": mech.paper_design("b"),
               "optimised": committed_study().design}
    for f in args.design:
        designs[f] = mech.load_design(f)
    load = objectives.load_wrench()
    t0 = time.perf_counter()
    summary, clearances, budgets, budget_rows = {}, {}, {}, {}
    for name, design in progress_bar(designs.items(), "designs", disable=args.no_progress):
        poses = objectives.design_checking_poses(design)
        eq = mech.solve_inverse(design, poses, load)
        clearances[name] = clearance_check(design, poses, eq)
        res = resonance(design, eq)
        eb, rows = budget(design, poses, load, cfg["machines"], cfg["mc_poses"], args.seed)
        budgets[name], budget_rows[name] = eb, rows
        stl = mech.export_geometry(design, out / "designs" / f"{name.strip('()')}.stl")
        summary[name] = {"poses": len(poses), "converged": bool(np.all(eq.converged)),
                         "clearance": clearances[name], "resonance": res,
                         "error_budget": rows, "stl": str(stl.relative_to(out))}
    summary["seconds"] = time.perf_counter() - t0
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    (out / "error_budget.json").write_text(json.dumps({
        name: {"rms_position_mm": eb.rms_position.tolist(),
               "p99_position_mm": eb.p99_position.tolist(),
               "rms_rotation_rad": eb.rms_rotation.tolist(),
               "p99_rotation_rad": eb.p99_rotation.tolist(), "poses": eb.poses.tolist()}
        for name, eb in budgets.items()}))
    plot_budgets(budgets, out / "error_budget.png")
    fb = summary["(b)"]["resonance"]["min_first_hz"]
    rows = []
    for name in designs:
        s = summary[name]
        c = s["clearance"]["least_mm"]
        rows.append((name, c["limb_limb"], c["limb_platform"], c["limb_base"], c["carriage"],
                     s["clearance"]["never_above_fcl"], s["resonance"]["min_first_hz"],
                     s["resonance"]["min_first_hz"] / fb,
                     s["error_budget"]["rms_position_um"]["max"],
                     s["error_budget"]["p99_position_um"]["max"],
                     s["error_budget"]["rms_rotation_urad"]["max"],
                     "%.3f-%.3f" % tuple(s["error_budget"]["monte_carlo"][
                         "rms_position_ratio_mc_over_first_order"])))
    cli.summary_table("buildable designs (loop checking poses, 27 N, 2.752 kg)", rows, (
        "design", "limb-limb mm", "limb-platform mm", "limb-base mm", "carriage mm",
        "<= fcl", "min f1 Hz", "f1 / (b)", "RMS pos um (max)", "p99 pos um (max)",
        "RMS rot urad (max)", "MC / 1st order RMS"))
    ok = all(summary[n]["clearance"]["never_above_fcl"] for n in designs) and all(
        abs(r - 1) <= MC_BAR for n in designs
        for r in summary[n]["error_budget"]["monte_carlo"]["rms_position_ratio_mc_over_first_order"])
    print(f"\n{'ok' if ok else 'FAILED'}: smooth clearances never above fcl's; Monte Carlo RMS "
          f"within {MC_BAR:.0%} of the first order ({summary['seconds']:.0f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
