"""The micro stage: the PRBM against the beam model, macro-micro positioning, the PZT stroke map.

Run `python -m experiments.micro_stage [--quick] [--seed N] [--out results/micro_stage]
[--design PATH]` (the seed draws the micro motions of 1).

1. PRBM versus beam model (`mechanism.compliant.prbm` against `mechanism.solve_micro`), under the
paper's
   27 N: at home and the paper's six poses (sliders at rigid IK), the extensions each model needs
   for random micro motions within +-20 um and +-1 mrad, their difference as a share of the beam
   model's, and the platform stiffness. Then where the PRBM stops being good enough (its
   extensions within `prbm.GOOD_ENOUGH` of the beam model's): along the hinge length (Howell's pivot
   wants hinges much shorter than the strut) and along ever larger macro poses.
2. Macro-micro positioning (`mechanism.solve_macro_micro`) of the paper's six poses on (a), (b)
   and the optimised design, with each macro law: the pose reached, in nm and urad.
3. The PZT stroke needed over the workspace when the macro stage uses rigid IK (the paper's
   corrected values, left to the micro stage), on the sections z = 0 and y = 0, against the
   stroke of the struts' stacks (`mechanism.design.PZT_STROKE`).
4. (Not in --quick.) A design optimised from (b) for the largest workspace with the micro stage
   absorbing every correction (`optimize.objectives.Estimator(micro=True)`), mapped as in 3.

Writes prbm_vs_beam.json/.png (`plot_prbm_errors`), macro_micro.json, pzt_stroke_map.json/.png
(`plot_stroke_maps`) and summary.json; see experiments/README.md. Exits with status 1 where a
macro-micro positioning within the strokes misses 1 nm or 1 urad.
"""

import dataclasses
import json
import time

import matplotlib.colors
import matplotlib.lines
import numpy as np
from matplotlib.figure import Figure

import mechanism as mech
from mechanism import prbm
from mechanism.core.progress import progress_bar
from mechanism.design import PZT_STROKE
from optimize import objectives
from optimize.optimizer import Problem, Settings, optimize
from optimize.parametrization import Parametrization
from optimize.study import committed_study

from . import cli


TARGET_NM, TARGET_URAD = 1.0, 1.0
FULL = {"micro_samples": 32, "grid": 41, "hinge_lengths": np.linspace(4.0, 24.0, 11),
        "amplitudes": np.linspace(0.0, 1.0, 9), "micro_settings": Settings(outer=3, inner_steps=8)}
QUICK = {"micro_samples": 8, "grid": 15, "hinge_lengths": np.linspace(4.0, 24.0, 4),
         "amplitudes": np.linspace(0.0, 1.0, 3), "micro_settings": None}
AMPLITUDE_POSES = {"z 4 mm": [0, 0, 4, 0, 0, 0], "x 4 mm": [4, 0, 0, 0, 0, 0],
                   "rotation 3, 3, 3 deg": [0, 0, 0, 3, 3, 3]}
"""Macro poses [mm, deg] scaled by `amplitudes` in the sweep of where the PRBM stops."""


def prbm_study(designs, plan, load, seed=0, progress=True):
    offsets = prbm.micro_motions(plan["micro_samples"], seed)
    table2 = mech.reference.paper_tables()["table2"]
    macro = {"home": [0, 0, 0, 0, 0, 0], **{str(row["pose"]): row["pose"] for row in table2}}
    poses = {}
    for name, d in designs.items():
        poses[name] = {label: prbm.compare_with_beam(d, mech.pose_from_degrees(p), offsets, load)
                       for label, p in macro.items()}
        worst = max(poses[name].values(), key=lambda r: r["extension_error"])
        print(f"PRBM vs beam, {name}: extensions within {100 * worst['extension_error']:.2f} % "
              f"over {len(macro)} macro poses")
    b = designs["(b)"]
    hinge = []
    for length in progress_bar(plan["hinge_lengths"], progress, desc="PRBM along the hinge length",
                               leave=False):
        d = dataclasses.replace(b, hinge_length=float(length))
        row = prbm.compare_with_beam(d, np.zeros(6), offsets, load)
        hinge.append({"hinge_length_mm": float(length),
                      "ratio": float(length) / float(d.strut_length), **row})
    amplitude = {}
    for label, pose in AMPLITUDE_POSES.items():
        amplitude[label] = {name: [{"scale": float(s), **prbm.compare_with_beam(
            d, mech.pose_from_degrees(s * np.asarray(pose, float)), offsets, load)}
            for s in plan["amplitudes"]] for name, d in designs.items() if name != "optimised"}
    return {"good_enough": prbm.GOOD_ENOUGH,
            "micro_range": {"translation_mm": prbm.MICRO_TRANSLATION,
                            "rotation_rad": prbm.MICRO_ROTATION, "samples": int(len(offsets))},
            "springs": {name: {k: float(v) for k, v in prbm.springs(d)._asdict().items()}
                        for name, d in designs.items()},
            "macro_poses": poses, "hinge_length": hinge, "amplitude": amplitude}


def macro_micro_rows(designs, load):
    table2 = mech.reference.paper_tables()["table2"]
    poses = mech.pose_from_degrees([row["pose"] for row in table2])
    rows = []
    for name, d in designs.items():
        for macro in mech.macro_micro.MACROS:
            r = mech.solve_macro_micro(d, poses, load, macro=macro)
            for k, row in enumerate(table2):
                rows.append({
                    "structure": name, "pose": row["pose"], "macro": macro,
                    "inputs": np.asarray(r.inputs[k]).round(9).tolist(),
                    "extensions_um": (1e3 * np.asarray(r.extensions[k])).round(6).tolist(),
                    "pose_error_nm": float(1e6 * r.translation_error[k]),
                    "rotation_error_urad": float(1e6 * r.rotation_error[k]),
                    "result": int(r.result[k]), "result_text": mech.describe(r.result[k])})
    return rows


def _summary_of_map(m, allowable):
    share = np.asarray(m["stroke_share"], float)
    stress = np.asarray(m["hinge_stress_mpa"], float)
    inside = np.isfinite(share)
    safe = inside & (stress <= allowable)
    return {"plane": m["plane"], "points": int(inside.sum()),
            "max_share": float(np.nanmax(share)),
            "absorbed_share_of_points": float(np.mean(share[inside] <= 1.0)),
            "absorbed_within_stress_limit": float(np.mean(share[safe] <= 1.0)) if safe.any()
            else None}


def _loop_measures(m):
    return {"workspace_mm3": float(m.workspace),
            "smooth_max_correction_mm": float(m.smooth_max_correction),
            "max_correction_mm": float(m.max_correction), "micro_stroke": float(m.micro_stroke),
            "max_hinge_stress_MPa": float(m.max_hinge_stress), "converged": bool(m.converged)}


def optimise_for_micro_stage(settings, progress=True):
    """From (b), the largest stress-limited workspace with the max correction no larger than
    (b)'s and the micro stage absorbing every correction at the checking poses
    (`Estimator(micro=True)`: the constraint micro_stroke <= 1), by the optimiser of
    experiments.optimize_layout; the loop estimator's measures before and after."""
    b = mech.paper_design("b")
    par = Parametrization(b)
    estimator = dataclasses.replace(objectives.LOOP, micro=True)
    start = objectives.evaluate(b, estimator)
    problem = Problem(par, objectives.reference_limits(), float(start.workspace), estimator)
    run = optimize(problem, par.from_design(b), float(start.smooth_max_correction), settings,
                   progress=progress, label="for the micro stage")
    design = par.to_design(run.u)
    end = objectives.evaluate(design, estimator)
    print(f"optimised for the micro stage: loop workspace {float(start.workspace):.1f} -> "
          f"{float(end.workspace):.1f} mm^3, micro stroke share {float(start.micro_stroke):.2f}"
          f" -> {float(end.micro_stroke):.2f}, feasible {run.feasible}, {run.wall_s:.0f} s")
    return design, {"start_b": _loop_measures(start), "end": _loop_measures(end),
                    "feasible": bool(run.feasible), "evaluations": int(run.evaluations),
                    "wall_s": float(run.wall_s), "settings": dataclasses.asdict(settings)}


def plot_prbm_errors(study: dict):
    """The PRBM against the beam model (prbm_vs_beam.png from `prbm_study`'s dict): the
    share by which the PRBM's extensions for micro motions differ from the beam model's, at the
    paper's macro poses, along the hinge length and along growing macro poses, against the
    study's "good enough" line.

    Returns:
        The matplotlib Figure.
    """
    fig = Figure(figsize=(17, 4.8))
    good = 100 * study["good_enough"]
    ax = fig.add_subplot(1, 3, 1)
    names = list(study["macro_poses"])
    labels = list(next(iter(study["macro_poses"].values())))
    width = 0.8 / len(names)
    for k, name in enumerate(names):
        rows = [study["macro_poses"][name][p] for p in labels]
        x = np.arange(len(labels)) + (k - (len(names) - 1) / 2) * width
        ax.bar(x, [100 * r["extension_error"] for r in rows], width,
               label=f"{name}: extensions", color=f"C{k}")
        ax.plot(x, [100 * r["stiffness_error"] for r in rows], "v", color=f"C{k}", mec="k",
                label=f"{name}: stiffness")
    ax.axhline(good, color="k", ls="--", lw=1, label=f"good enough ({good:g} %)")
    ax.set(yscale="log", ylabel="PRBM error (% of the beam model's)",
           title="at the paper's macro poses (sliders at rigid IK)")
    ax.set_xticks(np.arange(len(labels)), labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylim(top=10 * ax.get_ylim()[1])     # room for the legend above the markers
    ax.legend(fontsize=7, loc="upper left", ncol=2)
    ax.grid(alpha=0.3, axis="y")

    ax = fig.add_subplot(1, 3, 2)
    rows = study["hinge_length"]
    ax.plot([r["ratio"] for r in rows], [100 * r["extension_error"] for r in rows], "o-",
            label="extensions")
    ax.plot([r["ratio"] for r in rows], [100 * r["stiffness_error"] for r in rows], "s--",
            label="stiffness (diagonal)")
    ax.axhline(good, color="k", ls="--", lw=1, label=f"good enough ({good:g} %)")
    ax.axvline(0.1, color="C3", ls=":", lw=1.2, label="Howell: hinge <= strut / 10")
    ax.set(yscale="log", xlabel="hinge length / strut length l_f / l_s",
           ylabel="PRBM error (%)", title="(b) at home, hinge length 4-24 mm")
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)

    ax = fig.add_subplot(1, 3, 3)
    for k, (label, per_design) in enumerate(study["amplitude"].items()):
        for style, (name, rows) in zip(("-", "--", ":"), per_design.items(), strict=False):
            ax.plot([r["scale"] for r in rows], [100 * r["extension_error"] for r in rows],
                    style, marker="o", ms=3, color=f"C{k}", label=f"{name}: {label}")
    ax.axhline(good, color="k", ls="--", lw=1)
    ax.set(yscale="log", xlabel="macro pose, share of the full pose",
           ylabel="PRBM extension error (%)", title="along growing macro poses")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    r = study["micro_range"]
    fig.suptitle(f"PRBM (spring joints, Howell's small-length pivot) against the beam model: "
                 f"extensions for {r['samples']} micro motions within "
                 f"+-{1e3 * r['translation_mm']:g} um, +-{1e3 * r['rotation_rad']:g} mrad, "
                 "27 N load")
    fig.tight_layout()
    return fig


def plot_stroke_maps(maps: dict, allowable=None):
    """The PZT stroke the micro stage needs over workspace sections (pzt_stroke_map.png from
    pzt_stroke_map.json's maps): one row per design, one column per section; colour the largest
    |e - e_mid| over the struts as a share of half the stroke (1: the stroke's end, drawn as a
    black line), the kinematic section's boundary, and the hinge stress limit where given.

    Args:
        maps: {label: {plane: map}} with each map's "axis_mm", "stroke_share" (n, n; NaN outside
            the kinematic workspace), "hinge_stress_mpa" and "boundary_mm".
        allowable: Allowable hinge stress (MPa) to draw, or None.

    Returns:
        The matplotlib Figure.
    """
    planes = list(next(iter(maps.values())))
    fig = Figure(figsize=(5.6 * len(planes), 4.6 * len(maps)))
    norm = matplotlib.colors.Normalize(0.0, 2.0)    # the stroke's end mid-scale
    for row, (label, per_plane) in enumerate(maps.items()):
        for col, plane in enumerate(planes):
            m = per_plane[plane]
            ax = fig.add_subplot(len(maps), len(planes), row * len(planes) + col + 1)
            axis = np.asarray(m["axis_mm"])
            share = np.asarray(m["stroke_share"], float)
            mesh = ax.pcolormesh(axis, axis, share, norm=norm, cmap="viridis", shading="auto")
            if np.nanmax(share) >= 1.0:
                ax.contour(axis, axis, share, levels=[1.0], colors="k", linewidths=1.5)
            stress = np.asarray(m["hinge_stress_mpa"], float)
            if allowable is not None and np.nanmax(stress) >= allowable:
                ax.contour(axis, axis, stress, levels=[allowable], colors="C3",
                           linestyles="--", linewidths=1.2)
            boundary = np.asarray(m["boundary_mm"])
            ax.plot(*boundary.T, color="0.4", lw=1)
            absorbed = np.mean(share[np.isfinite(share)] <= 1.0)
            ax.set(aspect="equal", xlabel=f"{plane[0]} (mm)", ylabel=f"{plane[1]} (mm)",
                   title=f"{label}, section {'z' if plane == 'xy' else 'y'} = 0: stroke enough "
                         f"at {100 * absorbed:.0f} %,\nneeds up to {np.nanmax(share):.2f} x")
            fig.colorbar(mesh, ax=ax, extend="max",
                         label="needed extension / half the PZT stroke")
    handles = [matplotlib.lines.Line2D([], [], color="k", lw=1.5, label="stroke's end"),
               matplotlib.lines.Line2D([], [], color="0.4", lw=1, label="kinematic workspace")]
    if allowable is not None:
        handles.append(matplotlib.lines.Line2D([], [], color="C3", ls="--",
                                               label=f"hinge stress {allowable:.0f} MPa"))
    fig.legend(handles=handles, loc="lower center", ncol=len(handles))
    fig.suptitle("PZT stroke the micro stage needs with the sliders at rigid IK (27 N load)")
    fig.tight_layout(rect=(0, 0.03, 1, 0.98))
    return fig


def main(argv=None):
    parser = cli.parser(__doc__, "results/micro_stage",
                        "fewer samples, coarser maps, no optimisation")
    parser.add_argument("--design", default=None,
                        help="the optimised design (a design JSON file; default: the full "
                             "study's, optimize.study.committed_study)")
    args = parser.parse_args(argv)
    out = cli.start(args)
    plan = QUICK if args.quick else FULL
    t0 = time.perf_counter()
    load = np.asarray(objectives.load_wrench())
    designs = {"(a)": mech.paper_design("a"), "(b)": mech.paper_design("b"),
               "optimised": mech.load_design(args.design) if args.design
               else committed_study().design}
    allowable = float(objectives.allowable_stress(designs["(b)"]))

    study = prbm_study(designs, plan, load, args.seed, not args.no_progress)
    (out / "prbm_vs_beam.json").write_text(json.dumps(study, indent=1))
    plot_prbm_errors(study).savefig(out / "prbm_vs_beam.png", dpi=120)

    rows = macro_micro_rows(designs, load)
    (out / "macro_micro.json").write_text(json.dumps(rows, indent=1))
    within = [r for r in rows if not r["result"] & (mech.Result.OUTSIDE_EXTENSION
                                                     | mech.Result.OVER_STRESS)]
    missed = [r for r in within if not (r["pose_error_nm"] < TARGET_NM
                                        and r["rotation_error_urad"] < TARGET_URAD)]
    short = sorted({(r["structure"], str(r["pose"]), r["macro"]) for r in rows
                    if r["result"] & mech.Result.OUTSIDE_EXTENSION})
    worst_nm = max(r["pose_error_nm"] for r in rows)
    worst_urad = max(r["rotation_error_urad"] for r in rows)
    print(f"macro-micro: {len(rows)} positionings, worst {worst_nm:.2e} nm and {worst_urad:.2e} "
          f"urad; stroke short for {len(short)} (structure, pose, macro law): {short}")

    map_designs = dict(designs)
    micro_report = None
    if plan["micro_settings"] is not None:
        micro_design, micro_report = optimise_for_micro_stage(plan["micro_settings"],
                                                              progress=not args.no_progress)
        mech.save_design(micro_design, out / "micro_optimised.json")
        map_designs["micro-optimised"] = micro_design
    maps = {name: {plane: mech.maps.stroke_map(d, plane, plan["grid"], load).to_dict()
                    for plane in ("xy", "xz")}
            for name, d in map_designs.items()}
    (out / "pzt_stroke_map.json").write_text(json.dumps(
        {"pzt_stroke_mm": PZT_STROKE, "allowable_mpa": allowable, "maps": maps}))
    plot_stroke_maps(maps, allowable).savefig(out / "pzt_stroke_map.png", dpi=120)
    map_summary = {name: [_summary_of_map(m, allowable) for m in planes.values()]
                   for name, planes in maps.items()}
    for name, s in map_summary.items():
        print(f"stroke map {name}: " + "; ".join(
            f"{m['plane']} max {m['max_share']:.2f} of the stroke, absorbed at "
            f"{100 * m['absorbed_share_of_points']:.0f} % of the points" for m in s))

    summary = {"prbm_worst": {name: max(r["extension_error"] for r in p.values())
                              for name, p in study["macro_poses"].items()},
               "macro_micro_missed": len(missed), "stroke_short": short,
               "stroke_maps": map_summary, "optimised_for_micro_stage": micro_report,
               "wall_s": time.perf_counter() - t0}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    print(f"wrote {out}/ in {summary['wall_s']:.0f} s")
    table = [(f"PRBM extension error, {name} (worst of the paper's poses)", f"{100 * v:.2f} %")
             for name, v in summary["prbm_worst"].items()]
    table += [("macro-micro: worst pose error", f"{worst_nm:.1e} nm, {worst_urad:.1e} urad"),
              ("macro-micro: missed 1 nm / 1 urad within the strokes", len(missed)),
              ("macro-micro: stroke short for", len(short))]
    table += [(f"stroke map {name}, {m['plane']}: largest need / stroke enough at",
               f"{m['max_share']:.2f} x / {100 * m['absorbed_share_of_points']:.0f} %")
              for name, maps_ in map_summary.items() for m in maps_]
    table.append(("wall time", f"{summary['wall_s']:.0f} s"))
    cli.summary_table("Summary: the micro stage", table)
    return 1 if missed else 0


if __name__ == "__main__":
    raise SystemExit(main())
