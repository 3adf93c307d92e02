"""Verification against independent FE codes (OpenSees, CalculiX): the paper's ANSYS check redone.

Run `python -m experiments.verify_fe [--quick] [--out results/verify_fe]` (deterministic:
`--seed` is accepted for the common convention and draws nothing). Writes `table3.json`
(our inverse inputs and rigid-IK inputs applied in each code), `deflection.json` (home deflection
versus load), `fe_inverse.json` (our corrected values beside an OpenSees-driven inverse),
`calculix_gap.json` (CalculiX's expanded beams against beam theory on one hinge), `timing.json`,
`summary.json` and `verify_fe.png` (`plot_fe_check`); prints the tables. A code that is not
installed is left out and said so.

Max error ratio of a pose: max over components of |achieved - target| / max over components of
|target|, rotations (rad) multiplied by the platform radius r (mm) so that all six are lengths.
Exits with status 1 where a bar is missed (`BARS`: error ratio <= 1e-3; fe_inverse within 1 % or
2e-5 mm of our corrected values).
"""

import dataclasses
import json
import pathlib
import statistics
import sys
import time

import jax
import numpy as np
from matplotlib.figure import Figure

import mechanism as mech
from mechanism import fe, reference
from mechanism.core.progress import progress_bar
from optimize import objectives

from . import cli


LOAD_DIRECTION = np.asarray(objectives.load_wrench(1.0))  # the paper's load per N (N, N mm)
QUICK_POSES = {"a": [0, 2, 0, 0, 0, 1], "b": [0, 0, 0, 3, 3, 3]}  # mm, deg (Table II)

# Which of our element theories each code is compared with: OpenSees has the same one
# (Euler-Bernoulli, plain corotational strain); CalculiX's bricks carry shear, so our default.
OURS = {"opensees": {"model": mech.PLAIN_COROTATIONAL}, "calculix": {"model": mech.BeamModel()}}
FORWARD = {"opensees": fe.opensees_forward, "calculix": fe.calculix_forward}


BARS = {"opensees_error_ratio": 1e-3, "opensees_deflection": 1e-3}  # and fe_inverse within
# 1 % or 2e-5 mm of our corrected values


def _codes(wanted):
    """The installed FE codes among `wanted` (a note for each missing one)."""
    found = {"opensees": fe.opensees_available(), "calculix": fe.calculix_available()}
    found = {c: ok for c, ok in found.items() if c in wanted}
    for code, ok in found.items():
        if not ok:
            print(f"note: {code} not installed, left out (pip install -e '.[fe]' with libblas3/"
                  "liblapack3 for OpenSees; apt-get install calculix-ccx for CalculiX)")
    return [c for c, ok in found.items() if ok]


def _cases(quick):
    if quick:
        return [(s, p, objectives.LOAD_N) for s, p in QUICK_POSES.items()]
    poses = [row["pose"] for row in reference.table2_rows() if row["structure"] == "a"]
    return [(s, p, load) for s in ("a", "b") for p in poses for load in (0.0, objectives.LOAD_N)]


def table3(designs, cases, codes, progress=True):
    """Our inverse inputs and rigid-IK inputs applied in each code: rows of Table III's analogue."""
    rows = []
    for structure, pose_deg, load_n in progress_bar(cases, progress, desc="Table III cases"):
        design = designs[structure]
        pose = np.asarray(mech.pose_from_degrees(pose_deg))
        load = load_n * LOAD_DIRECTION
        rigid = np.asarray(mech.rigid_ik(design, pose)[0])
        for code in codes:
            ours = mech.solve_inverse(design, pose, load=load, **OURS[code])
            if not bool(ours.converged):
                raise RuntimeError(f"our inverse did not converge: {structure} {pose_deg}")
            for kind, inputs in (("hexaflex", np.asarray(ours.inputs)), ("rigid", rigid)):
                sol = FORWARD[code](design, inputs, load)
                error = sol.pose - pose
                rows.append({
                    "structure": structure, "pose": pose_deg, "load_N": load_n, "code": code,
                    "inputs_kind": kind, "inputs": inputs.tolist(),
                    "achieved": sol.pose.tolist(), "error": error.tolist(),
                    "max_error_ratio": fe.error_ratio(sol.pose, pose, design.platform_radius)
                    if sol.converged else None,
                    "converged": bool(sol.converged), "fe_seconds": sol.seconds,
                    "ours": dataclasses.asdict(OURS[code]["model"])})
                ratio = rows[-1]["max_error_ratio"]
                print(f"  table3 ({structure}) {pose_deg} {load_n:4.0f} N {code:8s} {kind:8s} "
                      + ("FE solve FAILED" if ratio is None else f"max error ratio {ratio:.2e}"),
                      flush=True)
    return rows


def deflection(designs, loads, codes):
    """Home z-deflection (mm) versus load (N): ours and each code, both structures."""
    out = []
    for structure, design in designs.items():
        wrenches = np.outer(loads, LOAD_DIRECTION)
        entry = {"structure": structure, "load_N": list(map(float, loads))}
        for code in ["ours"] + codes:
            if code == "ours":
                for name, kw in (("ours", OURS["calculix"]), ("ours_eb", OURS["opensees"])):
                    eq = mech.solve_forward(design, np.zeros((len(loads), 6)), load=wrenches, **kw)
                    entry[name] = np.asarray(eq.pose[:, 2]).tolist()
            else:
                sols = [FORWARD[code](design, np.zeros(6), w) for w in wrenches]
                if not all(s.converged for s in sols):
                    raise RuntimeError(f"{code}: a home deflection solve did not converge")
                entry[code] = [float(s.pose[2]) for s in sols]
        for code, ours in (("opensees", "ours_eb"), ("calculix", "ours")):
            if code in entry:
                rel = [abs(f / o - 1) for f, o in zip(entry[code], entry[ours], strict=True)
                       if o != 0]
                entry[f"{code}_max_rel_diff"] = max(rel) if rel else None
        out.append(entry)
        print(f"  deflection ({structure}) at {loads[-1]:.0f} N: ours {entry['ours'][-1]:.6e} mm"
              + "".join(f", {c} {entry[c][-1]:.6e}" for c in codes), flush=True)
    return out


def fe_driven_inverse(designs, cases):
    """Our corrected values beside OpenSees-driven ones (same mesh, same element theory)."""
    rows = []
    for structure, pose_deg, load_n in cases:
        design = designs[structure]
        pose = np.asarray(mech.pose_from_degrees(pose_deg))
        load = load_n * LOAD_DIRECTION
        rigid = np.asarray(mech.rigid_ik(design, pose)[0])
        ours = mech.solve_inverse(design, pose, load=load, **OURS["opensees"])
        driven = fe.fe_inverse(fe.opensees_forward, design, pose, load)
        fe_corrected = driven.inputs - rigid
        gap = np.abs(fe_corrected - np.asarray(ours.corrected))
        bound = np.maximum(0.01 * np.abs(fe_corrected), 2e-5)
        rows.append({"structure": structure, "pose": pose_deg, "load_N": load_n,
                     "ours_corrected": np.asarray(ours.corrected).tolist(),
                     "opensees_corrected": fe_corrected.tolist(), "abs_diff": gap.tolist(),
                     "within_1pc_or_2e-5": bool(driven.converged and np.all(gap <= bound)),
                     "opensees_converged": bool(driven.converged),
                     "opensees_outer_iterations": driven.iterations,
                     "opensees_seconds": driven.seconds})
        print(f"  FE-driven inverse ({structure}) {pose_deg} {load_n:4.0f} N: max |diff| "
              f"{gap.max():.1e} mm, within bound {rows[-1]['within_1pc_or_2e-5']}", flush=True)
    return rows


def timing(designs, codes, rows, inverse_rows):
    """Median seconds per FE solve and per FE-driven inverse, beside our single inverse solve."""
    design = designs["a"]
    poses = np.asarray(mech.pose_from_degrees([QUICK_POSES["a"]] * 5))
    jax.block_until_ready(mech.solve_inverse(design, poses[0]).inputs)
    ours = []
    for p in poses:
        t0 = time.perf_counter()
        jax.block_until_ready(mech.solve_inverse(design, p).inputs)
        ours.append(time.perf_counter() - t0)
    out = {"ours_inverse_ms": 1e3 * statistics.median(ours)}
    for code in codes:
        out[f"{code}_forward_ms"] = 1e3 * statistics.median(
            r["fe_seconds"] for r in rows if r["code"] == code)
    if inverse_rows:
        out["opensees_inverse_ms"] = 1e3 * statistics.median(
            r["opensees_seconds"] for r in inverse_rows)
    return out


def _shares(rows, code):
    """Max over cases of (error ratio with our inputs) / (error ratio with rigid-IK inputs): the
    part of the compliance effect the code sees differently from us (None without rows)."""
    ratios = []
    for r in rows:
        if r["code"] == code and r["inputs_kind"] == "hexaflex":
            rigid = [q for q in rows if q["code"] == code and q["inputs_kind"] == "rigid" and
                     (q["structure"], q["pose"], q["load_N"]) ==
                     (r["structure"], r["pose"], r["load_N"])][0]
            if r["max_error_ratio"] is not None and rigid["max_error_ratio"]:
                ratios.append(r["max_error_ratio"] / rigid["max_error_ratio"])
    return max(ratios) if ratios else None


def plot_fe_check(defl: list, rows: list):
    """The FE check's figure (verify_fe.png): the home deflection against the load in each code
    beside ours (the paper's Fig. 6 analogue, one panel per structure) and the error ratio of
    each case (its Table III analogue, log scale).

    Args:
        defl: deflection.json's entries (per structure: "load_N", curves in mm).
        rows: table3.json's rows ("structure", "pose", "load_N", "code",
            "inputs_kind", "max_error_ratio").

    Returns:
        The matplotlib Figure.
    """
    fig = Figure(figsize=(15, 4.2))
    axes = [fig.add_subplot(1, 3, k + 1) for k in range(3)]
    styles = {"ours": ("k-", "hexaflex (Timoshenko)"), "ours_eb": ("k--", "hexaflex (E-B, plain)"),
              "opensees": ("o", "OpenSees"), "calculix": ("s", "CalculiX")}
    for ax, entry in zip(axes[:2], defl, strict=True):
        for key, (style, label) in styles.items():
            if key in entry:
                ax.plot(entry["load_N"], 1e3 * np.asarray(entry[key]), style, label=label,
                        mfc="none")
        diffs = [f"{c}: {100 * entry[f'{c}_max_rel_diff']:.3f} %" for c in ("opensees", "calculix")
                 if entry.get(f"{c}_max_rel_diff") is not None]
        ax.text(0.03, 0.05, "max relative difference\n" + "\n".join(diffs),
                transform=ax.transAxes, fontsize=8)
        ax.set(xlabel="load along -z (N)", ylabel="home z-deflection (um)",
               title=f"structure ({entry['structure']}): Fig. 6 analogue")
        ax.legend()
    ax = axes[2]
    labels = list(dict.fromkeys((r["structure"], tuple(r["pose"]), r["load_N"]) for r in rows))
    for j, (code, kind) in enumerate([(c, k) for c in ("opensees", "calculix")
                                      for k in ("hexaflex", "rigid")]):
        values = []
        for lab in labels:
            match = [r for r in rows if (r["structure"], tuple(r["pose"]), r["load_N"]) == lab
                     and r["code"] == code and r["inputs_kind"] == kind]
            values.append(100 * match[0]["max_error_ratio"] if match and
                          match[0]["max_error_ratio"] is not None else np.nan)
        if not np.all(np.isnan(values)):
            ax.plot(range(len(labels)), values, "os^v"[j] + "-", label=f"{code}, {kind} inputs",
                    mfc="none")
    ax.set_yscale("log")
    ax.axhline(0.1, color="grey", lw=0.8)
    ax.set(xlabel="case: structure, Table II pose (1-6), load (N)", ylabel="max error ratio (%)",
           title="Table III analogue (line: 0.1 %)")
    poses = list(dict.fromkeys(p for _, p, _ in labels))
    ax.set_xticks(range(len(labels)))
    ax.set_xticklabels([f"{s} {poses.index(p) + 1} {load:.0f}" for s, p, load in labels],
                       fontsize=6, rotation=90)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def _plot(defl, rows, path):
    plot_fe_check(defl, rows).savefig(path, dpi=120)


def _print_table3(rows):
    print("\nTable III analogue: max error ratio (%) of the achieved pose, our inputs / rigid IK")
    print(f"{'':3s}{'pose (mm, deg)':26s}{'load':>6s}" + "".join(
        f"{c + ' ' + k:>20s}" for c in ("opensees", "calculix") for k in ("hexaflex", "rigid")))
    keys = sorted({(r["structure"], tuple(r["pose"]), r["load_N"]) for r in rows})
    for s, p, load in keys:
        line = f"{s:3s}{str(list(p)):26s}{load:6.0f}"
        for c in ("opensees", "calculix"):
            for k in ("hexaflex", "rigid"):
                m = [r for r in rows if (r["structure"], tuple(r["pose"]), r["load_N"]) ==
                     (s, p, load) and r["code"] == c and r["inputs_kind"] == k]
                v = m[0]["max_error_ratio"] if m else None
                line += f"{'-' if v is None else f'{100 * v:.2e}':>20s}"
        print(line)


def main(argv=None):
    parser = cli.parser(__doc__, "results/verify_fe",
                        "one pose per structure at 27 N, deflection at 0 and 27 N only")
    parser.add_argument("--codes", nargs="+", choices=sorted(FORWARD), default=sorted(FORWARD),
                        help="FE codes to run (those installed)")
    args = parser.parse_args(argv)
    mech.enable_compilation_cache()   # on by default in experiments (HEXAFLEX_CACHE_DIR)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    codes = _codes(args.codes)
    designs = {s: mech.paper_design(s) for s in ("a", "b")}
    print(f"mesh: {designs['a'].elements_per_hinge} elements per hinge, "
          f"{designs['a'].elements_per_strut} per strut (the default); codes: {codes}")
    cases = _cases(args.quick)

    rows = table3(designs, cases, codes, not args.no_progress)
    loads = (np.array([0.0, objectives.LOAD_N]) if args.quick
             else np.linspace(0.0, objectives.LOAD_N, 7))
    defl = deflection(designs, loads, codes)
    inverse_rows = fe_driven_inverse(designs, cases) if "opensees" in codes else []
    gap = {s: fe.calculix_hinge_gap(d) for s, d in designs.items()} if "calculix" in codes else {}
    times = timing(designs, codes, rows, inverse_rows)

    def worst(code, kind):
        v = [r["max_error_ratio"] for r in rows if r["code"] == code and r["inputs_kind"] == kind]
        return None if not v or None in v else max(v)

    summary = {
        "codes": codes, "quick": args.quick, "cases": len(cases),
        "mesh": {"elements_per_hinge": designs["a"].elements_per_hinge,
                 "elements_per_strut": designs["a"].elements_per_strut},
        "max_error_ratio": {f"{c}_{k}": worst(c, k) for c in codes
                            for k in ("hexaflex", "rigid")},
        "deflection_max_rel_diff": {e["structure"]: {c: e.get(f"{c}_max_rel_diff")
                                                      for c in codes} for e in defl},
        "fe_inverse_all_within": all(r["within_1pc_or_2e-5"] for r in inverse_rows)
        if inverse_rows else None,
        "fe_inverse_max_abs_diff_mm": max(max(r["abs_diff"]) for r in inverse_rows)
        if inverse_rows else None,
        "calculix_hinge_gap": gap,
        "calculix_share_of_correction": _shares(rows, "calculix"),
        "opensees_share_of_correction": _shares(rows, "opensees"),
        "timing": times,
        "error_ratio_definition": "max_k |achieved_k - target_k| / max_k |target_k|, rotations "
                                  "times the platform radius (mm/rad)",
    }
    bars = {}
    if "opensees" in codes:
        bars = {"opensees_error_ratio": worst("opensees", "hexaflex") is not None and
                worst("opensees", "hexaflex") <= BARS["opensees_error_ratio"],
                "opensees_deflection": all(e["opensees_max_rel_diff"] <=
                                           BARS["opensees_deflection"] for e in defl),
                "fe_inverse": bool(summary["fe_inverse_all_within"])}
    summary["bars"] = bars
    for name, data in (("table3", rows), ("deflection", defl), ("fe_inverse", inverse_rows),
                       ("calculix_gap", gap), ("timing", times), ("summary", summary)):
        (out / f"{name}.json").write_text(json.dumps(data, indent=1))
    _plot(defl, rows, out / "verify_fe.png")

    _print_table3(rows)
    print("\nsummary:", json.dumps({k: summary[k] for k in (
        "max_error_ratio", "deflection_max_rel_diff", "fe_inverse_all_within",
        "fe_inverse_max_abs_diff_mm", "calculix_hinge_gap", "calculix_share_of_correction",
        "timing", "bars")}, indent=1))
    print(f"wrote {out}/")
    table = [(f"{k.replace('_', ' ')}: max error ratio", v)
             for k, v in summary["max_error_ratio"].items()]
    table += [(f"({st}) {c} deflection: max relative difference", v)
              for st, per in summary["deflection_max_rel_diff"].items() for c, v in per.items()]
    table += [("OpenSees-driven inverse: max |diff| to our corrected values (mm)",
               summary["fe_inverse_max_abs_diff_mm"])]
    table += [(f"bar {k}", "passed" if ok else "FAILED") for k, ok in bars.items()]
    cli.summary_table("Summary: hexaflex against independent FE codes", table)
    if not all(bars.values()):
        print("FAILED bars: " + ", ".join(k for k, ok in bars.items() if not ok))
    return summary


if __name__ == "__main__":
    sys.exit(0 if all(main()["bars"].values()) else 1)
