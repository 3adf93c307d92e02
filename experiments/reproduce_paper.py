"""Reproduces the seed paper's results: Table II (rigid and corrected inputs), Fig. 5, Fig. 6.

Run `python -m experiments.reproduce_paper [--out DIR] [--quick] [--seed N]` (--quick: 200 000
Monte-Carlo samples and no mesh study); output files are described in experiments/README.md.
"""

import json
import pathlib
import time

import numpy as np

import mechanism as mech
import mechanism.plot  # noqa: F401
from mechanism import reference, workspace as ws_mod
from mechanism.core.progress import progress_bar
from optimize import objectives

from . import cli


STRUCTURES = ("a", "b")
LOAD_N = objectives.LOAD_N          # the paper's load, N, along -z (Section IV)
MESHES = (1, 2, 4, 8, 16, 32)       # elements per hinge in the convergence study
DEFLECTION_LOADS = np.linspace(0.0, LOAD_N, 10)


def _wrench(load_n):
    return np.asarray(objectives.load_wrench(load_n))


def rigid_table(designs):
    """Table II rigid inputs: ours beside the paper's (input motion - corrected value)."""
    rows = []
    for row in reference.table2_rows():
        design = designs[row["structure"]]
        inputs, real = mech.rigid_ik(design, mech.pose_from_degrees(row["pose"]))
        inputs = np.asarray(inputs)
        rows.append({
            "structure": row["structure"],
            "pose": row["pose"],
            "pose_printed": row["pose_printed"],
            "inputs": inputs.tolist(),
            "real_solution": np.asarray(real).tolist(),
            "paper_rigid": row["rigid"],
            "max_abs_diff_mm": float(np.max(np.abs(inputs - np.asarray(row["rigid"])))),
        })
    return rows


def workspace_summary(design, mc_samples, seed=0):
    """Ray-cast volume and extents, and the Monte-Carlo count as its independent check."""
    t0 = time.perf_counter()
    ws = ws_mod.workspace(design)
    volume = float(ws_mod.workspace_volume(design))
    t_ray = time.perf_counter() - t0
    mc_volume, mc_std, box = ws_mod.workspace_volume_monte_carlo(design, n_samples=mc_samples,
                                                                 seed=seed)
    return {
        "volume_mm3": volume,
        "extents_mm": {axis: [float(lo), float(hi)]
                       for axis, (lo, hi) in zip("xyz", np.asarray(ws.extents), strict=True)},
        "rays": int(ws.radii.shape[0]),
        "ray_cast_seconds": t_ray,
        "monte_carlo_volume_mm3": float(mc_volume),
        "monte_carlo_std_mm3": float(mc_std),
        "monte_carlo_samples": int(mc_samples),
        "relative_difference": float(volume / mc_volume - 1.0),
    }


def corrected_table(designs):
    """Table II corrected values: exact nonlinear inverse at 0 N and 27 N beside the paper's and
    the "paper method" (small-displacement linear model inverse minus exact rigid IK)."""
    rows = []
    paper_rows = reference.table2_rows()
    for s, design in designs.items():
        mine = [r for r in paper_rows if r["structure"] == s]
        poses = mech.pose_from_degrees([r["pose"] for r in mine])
        rigid, _ = mech.rigid_ik(design, poses)
        for load_n in (0.0, LOAD_N):
            eq = mech.solve_inverse(design, poses, load=_wrench(load_n))
            _, linear = mech.linear_inverse(design, poses, load=_wrench(load_n))
            _, linear_1 = mech.linear_inverse(mech.paper_design(s, 1, 1), poses,
                                              load=_wrench(load_n))
            for k, r in enumerate(mine):
                rows.append({
                    "structure": s, "pose": r["pose"], "load_N": load_n,
                    "rigid": np.asarray(rigid[k]).tolist(),
                    "inputs": np.asarray(eq.inputs[k]).tolist(),
                    "corrected": np.asarray(eq.corrected[k]).tolist(),
                    "paper_corrected": r["corrected"],
                    "converged": bool(eq.converged[k]),
                    "iterations": int(eq.iterations[k]),
                    "residual": float(eq.residual[k]),
                    "max_hinge_stress_MPa": float(np.max(eq.hinge_stress[k])),
                    "paper_method_corrected": np.asarray(linear[k]).tolist(),
                    "paper_method_corrected_one_element": np.asarray(linear_1[k]).tolist(),
                })
    return rows


def deflection_study(designs):
    """Home z-deflection (mm) versus load (N), nonlinear and linear (paper Fig. 6)."""
    out = {"loads_N": DEFLECTION_LOADS.tolist()}
    loads = np.stack([_wrench(f) for f in DEFLECTION_LOADS])
    zero = np.zeros((len(loads), 6))
    for s, design in designs.items():
        eq = mech.solve_forward(design, zero, load=loads)
        lin = mech.linear_forward(design, zero, load=loads)
        out[s] = {"nonlinear_mm": np.asarray(eq.pose[:, 2]).tolist(),
                  "linear_mm": np.asarray(lin[:, 2]).tolist(),
                  "converged": bool(np.all(eq.converged))}
    return out


def mesh_convergence(designs, progress=True):
    """Corrected values at 27 N for every mesh in MESHES (one element per strut)."""
    out = {"elements_per_hinge": list(MESHES), "elements_per_strut": 1, "load_N": LOAD_N}
    for s in designs:
        poses = mech.pose_from_degrees([r["pose"] for r in reference.table2_rows()
                                        if r["structure"] == s])
        runs = []
        for n in progress_bar(MESHES, progress, desc=f"mesh study ({s})", leave=False):
            t0 = time.perf_counter()
            eq = mech.solve_inverse(mech.paper_design(s, n, 1), poses, load=_wrench(LOAD_N))
            runs.append({"corrected": np.asarray(eq.corrected).tolist(),
                         "converged": bool(np.all(eq.converged)),
                         "seconds": time.perf_counter() - t0})
            print(f"    ({s}) {n:2d} elements per hinge: {runs[-1]['seconds']:5.1f} s")
        finest = np.asarray(runs[-1]["corrected"])
        for run in runs:
            run["max_abs_diff_to_finest_mm"] = float(np.max(np.abs(np.asarray(run["corrected"]) -
                                                                   finest)))
        out[s] = runs
    return out


def _plot_deflection(defl):
    curves = {}
    for s in STRUCTURES:
        curves[f"({s}) nonlinear (corotational beams)"] = defl[s]["nonlinear_mm"]
        curves[f"({s}) linear stiffness model"] = defl[s]["linear_mm"]
    return mech.plot.plot_deflection(defl["loads_N"], curves)


def _print_corrected(rows):
    print("\nTable II corrected values (mm) at 27 N: exact | paper | paper method (linear - rigid)")
    for row in rows:
        if row["load_N"] != LOAD_N:
            continue
        pose = " ".join(f"{v:g}" for v in row["pose"])
        fmt = lambda v: " ".join(f"{x:8.4f}" for x in v)  # noqa: E731
        print(f"({row['structure']}) [{pose:>13}] exact  {fmt(row['corrected'])}"
              f"   converged {row['converged']}, {row['max_hinge_stress_MPa']:.0f} MPa")
        print(f"{'':19} paper  {fmt(row['paper_corrected'])}")
        print(f"{'':19} method {fmt(row['paper_method_corrected'])}")


def _print_rigid(rows):
    print("\nTable II, rigid inputs (mm): ours vs the paper's input motion - corrected value")
    for row in rows:
        pose = " ".join(f"{v:g}" for v in row["pose"])
        ours = " ".join(f"{v:8.4f}" for v in row["inputs"])
        paper = " ".join(f"{v:8.4f}" for v in row["paper_rigid"])
        print(f"({row['structure']}) [{pose:>13}]  ours  {ours}")
        print(f"{'':19}  paper {paper}   max |diff| {row['max_abs_diff_mm']:.1e}")


def main(argv=None):
    parser = cli.parser(__doc__, "results/paper",
                        "200 000 Monte-Carlo samples, no mesh-convergence study")
    parser.add_argument("--mc-samples", type=int, default=None,
                        help="Monte-Carlo samples for the independent volume check (default "
                             "2 000 000; 200 000 with --quick)")
    parser.add_argument("--skip-mesh-study", action="store_true",
                        help="leave out the mesh-convergence study (the slowest part)")
    args = parser.parse_args(argv)
    t_start = time.perf_counter()
    mc_samples = args.mc_samples or (200_000 if args.quick else 2_000_000)
    skip_mesh = args.skip_mesh_study or args.quick
    mech.enable_compilation_cache()   # on by default in experiments (HEXAFLEX_CACHE_DIR)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    designs = {s: mech.paper_design(s) for s in STRUCTURES}

    print("[1/7] rigid inverse kinematics of the Table II poses")
    rows = rigid_table(designs)
    (out / "table2_rigid.json").write_text(json.dumps(rows, indent=1))
    _print_rigid(rows)

    print("\n[2/7] constant-orientation workspaces (strokes -5..+5 mm, zero orientation)")
    summary = {}
    for s, design in designs.items():
        summary[s] = workspace_summary(design, mc_samples, args.seed)
        w = summary[s]
        print(f"  ({s}) volume {w['volume_mm3']:8.2f} mm^3 (ray-cast, {w['rays']} rays); "
              f"Monte-Carlo {w['monte_carlo_volume_mm3']:8.2f} +- {w['monte_carlo_std_mm3']:.2f} "
              f"mm^3; difference {100 * w['relative_difference']:+.2f} %")
        print("       extents (mm): " + ", ".join(
            f"{k} [{lo:+.3f}, {hi:+.3f}]" for k, (lo, hi) in w["extents_mm"].items()))
    ratio = summary["b"]["volume_mm3"] / summary["a"]["volume_mm3"]
    print(f"  (b)/(a) volume ratio {ratio:.2f}: the paper says (b) has the larger workspace")
    (out / "workspace.json").write_text(json.dumps(summary, indent=1))

    print("\n[3/7] workspace figure (paper Fig. 5)")
    from mechanism.plot import plot_workspaces

    fig = plot_workspaces({f"({s})": d for s, d in designs.items()},
                          volumes={f"({s})": summary[s]["volume_mm3"] for s in designs})
    fig.savefig(out / "workspace.png", dpi=120)

    mesh = f"{designs['a'].elements_per_hinge} elements per hinge, " \
           f"{designs['a'].elements_per_strut} per strut, Timoshenko"
    print(f"\n[4/7] corrected inputs: nonlinear inverse solves ({mesh})")
    table2 = corrected_table(designs)
    (out / "table2.json").write_text(json.dumps(table2, indent=1))
    _print_corrected(table2)
    print(EXPLANATION)

    print("\n[5/7] home deflection versus load (paper Fig. 6)")
    defl = deflection_study(designs)
    (out / "deflection.json").write_text(json.dumps(defl, indent=1))
    _plot_deflection(defl).savefig(out / "deflection.png", dpi=120)
    for s in STRUCTURES:
        nl, li = defl[s]["nonlinear_mm"][-1], defl[s]["linear_mm"][-1]
        print(f"  ({s}) at {LOAD_N:g} N: nonlinear {1e3 * nl:.4f} um, linear {1e3 * li:.4f} um, "
              f"difference {100 * (nl / li - 1):+.4f} %")

    print("\n[6/7] platform stiffness at home (exact tangent)")
    stiffness = {}
    for s, design in designs.items():
        k, ok = mech.platform_stiffness(design)
        stiffness[s] = {"matrix": np.asarray(k).tolist(), "converged": bool(ok),
                        "units": "rows/cols [x, y, z mm, rx, ry, rz rad]: N/mm, N/rad, N*mm/mm, "
                                 "N*mm/rad"}
        d = np.diag(np.asarray(k))
        print(f"  ({s}) k_x {d[0]:.0f}, k_y {d[1]:.0f}, k_z {d[2]:.0f} N/mm; "
              f"k_rx {d[3]:.3g}, k_ry {d[4]:.3g}, k_rz {d[5]:.3g} N*mm/rad")
    (out / "stiffness.json").write_text(json.dumps(stiffness, indent=1))

    print("\n[7/7] mesh convergence of the corrected values (27 N)")
    conv = mesh_convergence(designs, not args.no_progress) if not skip_mesh else None
    if conv is not None:
        (out / "mesh_convergence.json").write_text(json.dumps(conv, indent=1))
        for s in STRUCTURES:
            diffs = ", ".join(f"{n}: {r['max_abs_diff_to_finest_mm']:.1e}"
                              for n, r in zip(MESHES, conv[s], strict=True))
            print(f"  ({s}) max |corrected - corrected(32)| (mm) by elements per hinge: {diffs}")
    print(f"\nwrote {', '.join(sorted(p.name for p in out.iterdir()))} to {out}/")
    _summary(rows, summary, table2, defl, stiffness, conv, time.perf_counter() - t_start)
    return {"table2_rigid": rows, "workspace": summary, "table2": table2, "deflection": defl,
            "stiffness": stiffness, "mesh_convergence": conv}


def _summary(rows, ws, table2, defl, stiffness, conv, wall_s):
    rigid = max(r["max_abs_diff_mm"] for r in rows)
    table = [("rigid IK against Table II, max |diff|", f"{rigid:.1e} mm")]
    for s in STRUCTURES:
        table.append((f"({s}) workspace volume (ray-cast / Monte-Carlo)",
                      f"{ws[s]['volume_mm3']:.1f} / {ws[s]['monte_carlo_volume_mm3']:.1f} mm^3"))
    table.append(("(b) / (a) volume", f"{ws['b']['volume_mm3'] / ws['a']['volume_mm3']:.2f}"))
    for s in STRUCTURES:
        worst = max(max(abs(v) for v in r["corrected"]) for r in table2
                    if r["structure"] == s and r["load_N"] == LOAD_N)
        table.append((f"({s}) max |corrected value| at {LOAD_N:g} N, Table II poses",
                      f"{1e3 * worst:.2f} um"))
        table.append((f"({s}) home deflection at {LOAD_N:g} N (nonlinear / linear)",
                      f"{1e3 * defl[s]['nonlinear_mm'][-1]:.3f} / "
                      f"{1e3 * defl[s]['linear_mm'][-1]:.3f} um"))
        table.append((f"({s}) k_z at home", f"{stiffness[s]['matrix'][2][2]:.0f} N/mm"))
    if conv is not None:
        table.append(("mesh: 2 elements per hinge against 32",
                      f"{max(conv[s][1]['max_abs_diff_to_finest_mm'] for s in STRUCTURES):.1e} mm"))
    table.append(("wall time", f"{wall_s:.0f} s"))
    cli.summary_table("Summary: the paper reproduced", table)


EXPLANATION = """
How these compare with the paper's Table II:
- The exact corrected values (nonlinear corotational beams, Newton to 1e-7 N) are about ten times
  smaller than the paper's for the pure-z poses. They are what a large-displacement solve of the
  structure gives; independent FE codes are the check (experiments/verify_fe: OpenSees agrees
  to 1e-3 of the motion, CalculiX within its hinge-stiffness gap).
- The "paper method" row is the small-displacement linear stiffness model (Eq. 1-7, straight home
  limbs) solved for the target pose, minus exact rigid IK. It has the paper's magnitudes and
  pattern (the + and -2 mm asymmetry, the limb ordering of the mixed poses) but the opposite
  sign: the paper's numbers look like rigid IK minus a linearised inverse, i.e. mostly the
  second-order kinematic error of a linear model, not the compliance of the hinges.
"""


if __name__ == "__main__":
    main()
