"""Reproduces the seed paper's results: Table II rigid inputs and the Fig. 5 workspaces.

Run `python -m experiments.reproduce_paper [--out DIR]`; output files are described in
experiments/README.md.
"""

import argparse
import json
import pathlib
import time

import numpy as np

import mechanism as mech
from mechanism import reference, workspace as ws_mod


STRUCTURES = ("a", "b")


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


def workspace_summary(design, mc_samples):
    """Ray-cast volume and extents, and the Monte-Carlo count as its independent check."""
    t0 = time.perf_counter()
    ws = ws_mod.workspace(design)
    volume = float(ws_mod.workspace_volume(design))
    t_ray = time.perf_counter() - t0
    mc_volume, mc_std, box = ws_mod.workspace_volume_monte_carlo(design, n_samples=mc_samples)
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


def _print_rigid(rows):
    print("\nTable II, rigid inputs (mm): ours vs the paper's input motion - corrected value")
    for row in rows:
        pose = " ".join(f"{v:g}" for v in row["pose"])
        ours = " ".join(f"{v:8.4f}" for v in row["inputs"])
        paper = " ".join(f"{v:8.4f}" for v in row["paper_rigid"])
        print(f"({row['structure']}) [{pose:>13}]  ours  {ours}")
        print(f"{'':19}  paper {paper}   max |diff| {row['max_abs_diff_mm']:.1e}")


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="results/paper", help="output folder")
    parser.add_argument("--mc-samples", type=int, default=2_000_000,
                        help="Monte-Carlo samples for the independent volume check")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    designs = {s: mech.paper_design(s) for s in STRUCTURES}

    print("[1/3] rigid inverse kinematics of the Table II poses")
    rows = rigid_table(designs)
    (out / "table2_rigid.json").write_text(json.dumps(rows, indent=1))
    _print_rigid(rows)

    print("\n[2/3] constant-orientation workspaces (strokes -5..+5 mm, zero orientation)")
    summary = {}
    for s, design in designs.items():
        summary[s] = workspace_summary(design, args.mc_samples)
        w = summary[s]
        print(f"  ({s}) volume {w['volume_mm3']:8.2f} mm^3 (ray-cast, {w['rays']} rays); "
              f"Monte-Carlo {w['monte_carlo_volume_mm3']:8.2f} +- {w['monte_carlo_std_mm3']:.2f} "
              f"mm^3; difference {100 * w['relative_difference']:+.2f} %")
        print("       extents (mm): " + ", ".join(
            f"{k} [{lo:+.3f}, {hi:+.3f}]" for k, (lo, hi) in w["extents_mm"].items()))
    ratio = summary["b"]["volume_mm3"] / summary["a"]["volume_mm3"]
    print(f"  (b)/(a) volume ratio {ratio:.2f}: the paper says (b) has the larger workspace")
    (out / "workspace.json").write_text(json.dumps(summary, indent=1))

    print("\n[3/3] workspace figure (paper Fig. 5)")
    from mechanism.plot import plot_workspaces

    fig = plot_workspaces({f"({s})": d for s, d in designs.items()},
                          volumes={f"({s})": summary[s]["volume_mm3"] for s in designs})
    fig.savefig(out / "workspace.png", dpi=120)
    print(f"\nwrote {', '.join(sorted(p.name for p in out.iterdir()))} to {out}/")
    return {"table2_rigid": rows, "workspace": summary}


if __name__ == "__main__":
    main()
