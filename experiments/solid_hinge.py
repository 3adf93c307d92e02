"""The hinge as a solid: one limb of the chosen design in CalculiX (C3D10, NLGEOM), worst pose.

Run `python -m experiments.solid_hinge [--quick] [--out results/solid_hinge] [--design FILE]`
(default the committed optimised design; `--design optimize/data/buildable.json`: the buildable
study's).

1. The worst pose: of the chosen design's (`optimize.study.committed_study`) 64 workspace
   checking poses (`optimize.objectives.design_checking_poses`) under the 27 N load, the one
   whose compliant inverse has the highest peak hinge stress, and the limb that carries it; that
   limb's end motions (`mechanism.verify.solid.worst_pose`).
2. The beam model of that limb under those motions (`solid.beam_limb`): against the mechanism's
   own solve (the same limb's end forces), and on a finer beam mesh.
3. The mesh-convergence study (`solid.mesh_study`) at the reference fillet `REFERENCE_FILLET`:
   the solid's end reactions, linear end stiffness (`solid.solid_stiffness`) and the stress
   concentration factors Kt of the four shoulders, at refined element sizes.
4. The fillet sweep: Kt and the stiffness for each fillet radius. A fillet makes the hinge act
   shorter, and the limb is driven by displacements, so the fillet that lowers Kt also raises
   the hinge's moments; the drawing therefore lengthens the hinge (`solid.lengthened`) by what
   its fillets take (first order, from the solid's end moments against the beam's).
5. The drawing: the smallest fillet whose Kt with the hinge so lengthened keeps the worst pose
   within the allowable stress (`optimize.objectives.allowable_stress`: limb Kt <= allowable /
   beam peak), checked by a run of the lengthened limb.

Writes summary.json (every comparison) and solid_hinge.png (Kt against element size and against
fillet radius). Exits with status 1 where the solid's stiffness differs from the beam model's by
more than 2 % at the finest mesh (`solid.SolidComparison.stiffness_difference`), or a solve
failed. Needs gmsh and CalculiX's ccx.
"""

import json
import time

import numpy as np
from matplotlib.figure import Figure

import mechanism as mech
from mechanism import fe, solid
from optimize import objectives
from optimize.study import committed_study

from . import cli


STIFFNESS_BAR = 0.02
REFERENCE_FILLET = 0.5
"""The fillet radius of the mesh-convergence study, mm."""

# "sizes": (size_hinge, size_fillet, size_strut) of the convergence study, mm; "sweep":
# (size_hinge, size_strut, size_fillet / rho) of the fillet sweep (fillet elements at most
# size_hinge; sizes of the convergence study's third mesh, so that the reference fillet's row is
# that mesh's, run once: its Kt is within 0.3 % of the finest's, measured); "stiffness": the
# linear end stiffness too (a second ccx run per mesh).
FULL = {"sizes": ((0.5, REFERENCE_FILLET / 4, 3.0), (0.42, REFERENCE_FILLET / 6, 2.5),
                  (0.35, REFERENCE_FILLET / 8, 2.0), (0.3, REFERENCE_FILLET / 12, 2.0)),
        "fillets": (0.25, 0.5, 0.75, 1.0), "sweep": (0.35, 2.0, 1.0 / 8), "stiffness": True}
QUICK = {"sizes": ((0.5, REFERENCE_FILLET / 4, 3.0), (0.42, REFERENCE_FILLET / 6, 2.5)),
         "fillets": (0.5, 1.0), "sweep": (0.5, 3.0, 1.0 / 4), "stiffness": False}


def _row(r: solid.SolidComparison) -> dict:
    """A comparison as JSON, with its hinge length and its shoulders' Kt (`shoulder_kt`)."""
    return {**r.summary(), "hinge_length": r.hinge_length, **r.shoulder_kt()}


def _percent(v):
    return "-" if v is None else f"{100 * v:+.2f} %"


def plot_study(convergence, sweep, kt_limit, drawing=None) -> Figure:
    """Kt against the fillet's element size (convergence, log scale) and against the fillet
    radius (sweep; the drawing's limb Kt, lengthened hinge, as a star)."""
    fig = Figure(figsize=(11, 4.2))
    ax1, ax2 = fig.subplots(1, 2)
    for ax, rows, key, label in ((ax1, convergence, "size_fillet",
                                  "element size on the fillet, mm"),
                                 (ax2, sweep, "fillet_radius", "fillet radius, mm")):
        x = np.array([r[key] for r in rows])
        for name, style in (("kt_clamp_side", "o-"), ("kt_strut_side", "s--")):
            ax.plot(x, [r[name] for r in rows], style, label=name.replace("_", " "))
        ax.plot(x, [r["limb_kt"] for r in rows], "k^:", label="limb (solid peak / beam peak)")
        ax.axhline(kt_limit, color="r", lw=0.8, label="allowable / beam peak")
        ax.set_xlabel(label)
        ax.set_ylabel("Kt")
        ax.grid(True, which="both", alpha=0.3)
    ax1.set_xscale("log")
    ax1.invert_xaxis()
    ax2.plot([r["fillet_radius"] for r in sweep], [r["kt_matched"] for r in sweep], "gv-.",
             label="clamp side, hinge lengthened (first order)")
    if drawing is not None:
        ax2.plot([drawing["fillet_radius"]], [drawing["limb_kt"]], "k*", ms=12,
                 label=f"the drawing: limb, l_f = {drawing['hinge_length']:.2f} mm")
    ax1.set_title(f"mesh convergence, fillet {REFERENCE_FILLET} mm")
    ax2.set_title("fillet sweep")
    ax2.legend(fontsize=8)
    fig.tight_layout()
    return fig


def main(argv=None):
    parser = cli.parser(__doc__, "results/solid_hinge",
                        "two coarse meshes, two fillets on a coarse mesh without the "
                        "stiffness runs")
    parser.add_argument("--design", default=None,
                        help="a design file (default: the committed optimised design)")
    args = parser.parse_args(argv)
    out = cli.start(args)
    if not (solid.calculix_solid_available() and fe.calculix_available()):
        print("needs gmsh (pip install gmsh) and CalculiX's ccx")
        return 1
    plan = QUICK if args.quick else FULL
    t0 = time.perf_counter()
    design = committed_study().design if args.design is None else mech.load_design(args.design)
    load = objectives.load_wrench()
    allowable = float(objectives.allowable_stress(design))

    poses = objectives.design_checking_poses(design)
    worst = solid.worst_pose(design, poses, load)
    motion = worst.motion
    beam = solid.beam_limb(design, motion)
    fine_beam = solid.beam_limb(design, motion, 8, 8)
    beam_vs_mechanism = float(np.max(np.abs(beam.reactions - worst.reactions))
                              / np.max(np.abs(worst.reactions)))
    beam_mesh_change = float(np.max(np.abs(beam.reactions - fine_beam.reactions))
                             / np.max(np.abs(fine_beam.reactions)))
    kt_limit = allowable / float(np.max(beam.hinge_stress))

    studied = solid.mesh_study(design, motion, REFERENCE_FILLET, plan["sizes"], beam,
                               stiffness=plan["stiffness"])
    h, s, ratio = plan["sweep"]
    done = {(r.fillet_radius, r.size_hinge, r.size_fillet, r.size_strut): r for r in studied}
    swept = []
    for rho in plan["fillets"]:
        f = min(h, ratio * rho)
        key = (rho, h, f, s)
        hit = [r for k, r in done.items() if np.allclose(k, key, rtol=1e-9)]
        swept.append(hit[0] if hit else solid.compare_limb(design, motion, rho, h, s, f, beam,
                                                          plan["stiffness"]))
    convergence, sweep = [_row(r) for r in studied], [_row(r) for r in swept]

    # The drawing: the smallest fillet whose Kt, with the hinge's bending stiffness given back
    # (`kt_matched`), keeps the worst pose within the allowable; its hinges lengthened by what
    # the fillets stiffen them: first order (moments ~ theta / l_f, theta ~ 1 / (l_s + l_f)),
    # then one secant step on the solid's end moments, the last run with the stiffness.
    fits = [r for r in sweep if r["converged"] and r["kt_matched"] <= kt_limit]
    pick = (min(fits, key=lambda r: r["fillet_radius"]) if fits else
            min((r for r in sweep if r["converged"]), key=lambda r: r["kt_matched"]))
    stiffer = float(np.mean(pick["moment_ratio"]))
    trials = [(0.0, stiffer)]
    delta = solid.compensating_lengthening(design, stiffer)
    for last in (False, True):
        check = _row(solid.compare_limb(
            design, motion, pick["fillet_radius"], pick["size_hinge"], pick["size_strut"],
            pick["size_fillet"], beam, plan["stiffness"] and last,
            solid_design=solid.lengthened(design, delta)))
        trials.append((delta, float(np.mean(check["moment_ratio"]))))
        (d0, m0), (d1, m1) = trials[-2:]
        if last or not check["converged"] or m1 == m0:
            break
        delta = d1 - m1 * (d1 - d0) / (m1 - m0)
    drawn = solid.lengthened(design, trials[-1][0])
    drawing_ok = check["converged"] and check["limb_kt"] <= kt_limit

    finest = convergence[-1]
    excess = studied[-1].axial_excess(design)
    summary = {
        "design": args.design or "optimize.study.committed_study (gradient_03)",
        "worst_pose": {"index": worst.index, "pose_mm_rad": worst.pose.tolist(),
                       "limb": worst.limb, "hinge": ["base", "platform"][worst.hinge],
                       "beam_hinge_stress_MPa": worst.hinge_stress,
                       "inputs_mm": worst.inputs.tolist(),
                       "end_translations_mm": motion.translations.tolist(),
                       "end_rotations_rad": motion.rotations.tolist(),
                       "mechanism_reactions": worst.reactions.tolist()},
        "beam": {"reactions": beam.reactions.tolist(),
                 "shoulder_stress_MPa": beam.junction_stress.tolist(),
                 "hinge_stress_MPa": beam.hinge_stress.tolist(),
                 "against_mechanism_solve": beam_vs_mechanism,
                 "mesh_2_1_against_8_8": beam_mesh_change,
                 "linear_stiffness": solid.beam_stiffness(design).terms.tolist(),
                 "stiffness_terms": list(solid.STIFFNESS_TERMS)},
        "allowable_stress_MPa": allowable,
        "kt_limit": kt_limit,
        "convergence": convergence,
        "fillet_sweep": sweep,
        "axial_excess_finest": excess,
        "drawing": {"fillet_radius_mm": pick["fillet_radius"],
                    "hinge_length_mm": float(drawn.hinge_length),
                    "strut_length_mm": float(drawn.strut_length),
                    "lengthened_by_mm": trials[-1][0],
                    "trials_delta_mm_moment_ratio": trials,
                    "within_allowable": drawing_ok, "check": check},
        "stiffness_difference_finest": finest["stiffness_difference"],
        "stiffness_bar": STIFFNESS_BAR,
        "wall_s": time.perf_counter() - t0,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    plot_study(convergence, sweep, kt_limit, check).savefig(out / "solid_hinge.png", dpi=120)

    names = solid.STIFFNESS_TERMS
    table = [("worst pose (index: x y z mm)",
              f"{worst.index}: " + " ".join(f"{v:.3f}" for v in worst.pose[:3])),
             ("limb, hinge; beam peak hinge stress",
              f"{worst.limb}, {['base', 'platform'][worst.hinge]}; {worst.hinge_stress:.1f} MPa"),
             ("allowable stress; Kt limit (allowable / beam peak)",
              f"{allowable:.1f} MPa; {kt_limit:.3f}"),
             ("beam limb against the mechanism's solve", f"{beam_vs_mechanism:.1e} relative"),
             ("beam mesh 2/1 against 8/8 elements", f"{beam_mesh_change:.1e} relative")]
    cli.summary_table("Summary: solid hinge, the worst pose", table)
    header = ("fillet mm", "l_f mm", "sizes mm (hinge/fillet/strut)", "elements",
              "Kt clamp/strut side", "matched", "limb Kt", "mid-hinge", "|M|", "axial force",
              "stiffness terms " + "/".join(names), "ccx s")
    for title, rows in (("mesh convergence", convergence), ("fillet sweep", sweep),
                        ("the drawing", [check])):
        cli.summary_table(f"Summary: solid hinge, {title} (solid against beam)", [
            (r["fillet_radius"], f"{r['hinge_length']:.3f}",
             f"{r['size_hinge']:.3g}/{r['size_fillet']:.3g}/{r['size_strut']:.3g}",
             r["n_elements"],
             f"{r['kt_clamp_side']:.3f}/{r['kt_strut_side']:.3f} (+-{r['kt_pair_spread']:.3f})",
             f"{r['kt_matched']:.3f}", f"{r['limb_kt']:.3f}", f"{np.mean(r['mid_ratio']):.3f}",
             _percent(r["moment_ratio"][0]), _percent(r["axial_difference"][0]),
             " ".join(_percent(v) for v in (r["stiffness_terms_difference"] or [])),
             f"{r['ccx_seconds']:.0f}" + ("" if r["converged"] else f" ({r['result']})"))
            for r in rows], header)
    cli.summary_table("Summary: solid hinge", [
        ("stiffness difference at the finest mesh", _percent(finest["stiffness_difference"])),
        ("axial: excess compliance per shoulder; as hinge length",
         "-" if excess["mm_per_N"] is None else
         f"{excess['per_shoulder_mm_per_N']:.3g} mm/N; +{excess['hinge_length_mm']:.2f} mm"),
        ("the drawing: fillet, hinge length between shoulders, strut",
         f"R {pick['fillet_radius']} mm, {float(drawn.hinge_length):.2f} mm, "
         f"{float(drawn.strut_length):.2f} mm"),
        ("the drawing's limb Kt against the limit",
         f"{check['limb_kt']:.3f} {'<=' if drawing_ok else '>'} {kt_limit:.3f}"),
        ("wall time", f"{summary['wall_s']:.0f} s")])
    print(f"wrote {out}/")
    failed = (not all(r["converged"] for r in convergence + sweep + [check])
              or finest["stiffness_difference"] > STIFFNESS_BAR)
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
