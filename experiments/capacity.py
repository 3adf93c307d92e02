"""Load capacity and fatigue life of (a), (b) and the committed designs, with OpenSees' check of
the stability limit.

Run `python -m experiments.capacity [--quick] [--seed N] [--out results/capacity]`.

The designs: (a), (b), the optimised, the buildable and the buildable one chosen under a life of
1e9 cycles and 3 x the payload (`optimize.study.life_design`).

1. Capacity (`mechanism.analysis.capacity.payload_capacity`): the stage positioned at home and at
   poses inside the region it claims (`optimize.objectives.design_checking_poses`, a spread of
   them; the stress-limited workspace, the fatigue-limited one for the design chosen under a
   life), carrying one load, then loaded further: the least factor over the poses,
   which limit comes first (stability or the allowable stress) and where. Three loads: the
   paper's payload (27 N along -z), the same force sideways (+x: a process force, a tilted
   mounting) and a twist of 540 N*mm about z (27 N at 20 mm).
2. Fatigue (`mechanism.analysis.fatigue`): the life of each pose's cycle from home and back
   under the payload, the least; the fatigue-limited workspace at 1e9 cycles beside the
   stress-limited one.
3. OpenSees (`mechanism.verify.fe.opensees_modes`, the same beams: `mech.PLAIN_COROTATIONAL`):
   (b) twisted at home (and, in the full run, at two poses): OpenSees' stability factor, the zero
   of the lowest eigenvalue of its loaded tangent, (2 pi f_1)^2, on the line through 97 and 98 %
   of ours (bracketed with the same beams to 0.03 %), against ours; our own eigenvalues
   extrapolated alike beside it (the extrapolation's error). Past its bifurcation OpenSees' load
   steps can land on a stable buckled branch, so bracketing its convergence would not do. Exits
   1 beyond 2 %.

The full run also maps (b)'s capacity over the section z = 0 under the payload and sideways
(capacity_map.png).

Writes capacity.json, fatigue.json, opensees.json, capacity.png, capacity_map.png (full run) and
summary.json; see
experiments/README.md.
"""

import dataclasses
import json
import time

import numpy as np
from matplotlib.figure import Figure

import mechanism as mech
import mechanism.plot  # noqa: F401
from mechanism import capacity, fatigue, fe
from mechanism.core.progress import progress_bar
from optimize import objectives
from optimize.study import committed_study, life_design

from . import cli


OPENSEES_BAR = 0.02
LIFE = 1e9
LOADS = {"payload -z": mech.reference.paper_load(),
         "sideways +x": np.array([27.0, 0, 0, 0, 0, 0]),
         "twist z": np.array([0, 0, 0, 0, 0, 540.0])}
FULL = {"poses": 16, "points": 16, "rounds": 4, "max_factor": 400.0, "rays": (8, 16),
        "opensees_poses": 3, "fractions": (0.97, 0.98), "map": 13}
QUICK = {"poses": 4, "points": 8, "rounds": 3, "max_factor": 400.0, "rays": (4, 8),
         "opensees_poses": 1, "fractions": (0.97, 0.98), "map": 0}
MAP_LOADS = ("payload -z", "sideways +x")


CLAIMED = {"buildable, life": dataclasses.replace(objectives.LOOP, life_cycles=LIFE)}
"""The region a design claims where it is not its stress-limited workspace: the design chosen
under a life (`optimize.study.life_design`) claims the fatigue-limited one."""


def spread_poses(design, n, estimator=objectives.LOOP):
    """Home and n - 1 of the design's checking poses (both fractions of every ray, taken evenly)
    in the region `estimator` claims (its stress-limited workspace; the fatigue-limited one with
    `Estimator.life_cycles`), where its hinges are most bent at 0.9 of the boundary."""
    poses = np.asarray(objectives.design_checking_poses(design, estimator))
    keep = np.linspace(0, len(poses) - 1, n - 1).round().astype(int)
    return np.concatenate([np.zeros((1, 6)), poses[keep]])


def capacities(designs, plan, show):
    out = {}
    for name, d in progress_bar(designs.items(), desc="capacity", enabled=show):
        poses = spread_poses(d, plan["poses"], CLAIMED.get(name, objectives.LOOP))
        out[name] = {}
        for load_name, direction in LOADS.items():
            cap = capacity.payload_capacity(d, poses, direction, plan["max_factor"],
                                            plan["points"], plan["rounds"])
            per = cap.per_pose
            out[name][load_name] = {
                "factor": cap.factor, "governing": cap.governing, "pose": cap.pose.tolist(),
                "home_factor": float(per.factor[0]), "home_governing": str(per.governing[0]),
                "stability_factors": per.stability_factor.tolist(),
                "yield_factors": per.yield_factor.tolist(),
                "limits": per.limit.tolist(), "result": per.result.tolist()}
    return out


def lives(designs, plan, show):
    out = {}
    for name, d in progress_bar(designs.items(), desc="fatigue", enabled=show):
        poses = spread_poses(d, plan["poses"], CLAIMED.get(name, objectives.LOOP))[1:]
        f = fatigue.fatigue_life(d, poses)
        opts = dict(n_theta=plan["rays"][0], n_phi=plan["rays"][1])
        fw = fatigue.fatigue_limited_workspace(d, LIFE, **opts)
        sw = mech.workspace.stress_limited_workspace(d, mech.reference.paper_load(),
                                                     mech.design.allowable_stress(d), **opts)
        out[name] = {"least_life": float(f.life.min()), "lives": f.life.tolist(),
                     "governing": f.governing.tolist(),
                     "fatigue_allowable_MPa": fw.allowable,
                     "fatigue_limited_volume_mm3": float(fw.workspace.volume),
                     "stress_limited_volume_mm3": float(sw.volume),
                     "kinematic_volume_mm3": float(sw.kinematic_volume)}
    return out


def _zero(t, f):
    """The zero of f^2 (the eigenvalue, up to the mass) on the line through the two points."""
    lam = np.asarray(f) ** 2
    return float(t[1] + lam[1] * (t[1] - t[0]) / (lam[0] - lam[1]))


def opensees_check(design, inputs, direction, factor, fractions, model):
    """OpenSees' stability factor: the zero of its lowest eigenvalue (2 pi f_1)^2 of the loaded
    tangent, extrapolated on the line through two factors just below ours (`fractions` of our
    bracketed `factor`; a bifurcation's eigenvalue falls linearly through zero). Ours
    extrapolated alike beside it: the extrapolation's own error."""
    t = np.asarray(fractions) * factor
    theirs, ours = [], []
    for ti in t:
        m = fe.opensees_modes(design, inputs, ti * direction, objectives.PAYLOAD_KG, n_modes=1)
        theirs.append(float(m.frequencies_hz[0]) if m.converged else float("nan"))
        eq = mech.solve_forward(design, inputs, ti * direction, model=model)
        ours.append(float(mech.modes_at(design, eq, objectives.PAYLOAD_KG, n_modes=1)
                          .frequencies_hz[0]))
    opensees = _zero(t, theirs)
    return {"factors": t.tolist(), "opensees_frequencies_hz": theirs,
            "our_frequencies_hz": ours, "opensees_factor": opensees, "our_factor": factor,
            "our_extrapolated_factor": _zero(t, ours), "relative": opensees / factor - 1.0}


def opensees_agreement(plan, show):
    b = mech.paper_design("b")
    model = mech.PLAIN_COROTATIONAL
    poses = np.array([[0, 0, 0, 0, 0, 0], [1.0, 0.5, 0, 0, 0, 0], [-0.5, 1.0, 0.5, 0, 0, 0]])
    poses = poses[:plan["opensees_poses"]]
    inputs = np.asarray(mech.rigid_ik(b, poses)[0])
    direction = LOADS["twist z"]
    cap = capacity.critical_load(b, inputs, direction, plan["max_factor"], 16, 4, model=model)
    out = []
    for k in progress_bar(range(len(poses)), desc="OpenSees", enabled=show):
        row = opensees_check(b, inputs[k], direction, float(cap.stability_factor[k]),
                             plan["fractions"], model)
        out.append({"pose": poses[k].tolist(), "limit": str(cap.limit[k]), **row})
    return out


def capacity_maps(plan, path, show):
    """(b)'s capacity over the section z = 0 (`maps.capacity_map`, plan["map"] points a side)
    under the payload and the same force sideways, with the allowable stress's contour under one
    load (the stress-limited workspace's edge), drawn to `path`; each map's least and most."""
    b = mech.paper_design("b")
    allowable = float(mech.design.allowable_stress(b))
    fig = Figure(figsize=(11.5, 4.8), layout="constrained")
    out = {}
    for ax, name in zip(fig.subplots(1, 2), progress_bar(MAP_LOADS, desc="maps", enabled=show),
                        strict=True):
        m = mech.maps.capacity_map(b, "xy", plan["map"], load=LOADS[name],
                                   max_factor=plan["max_factor"])
        values, codes = np.asarray(m.capacity), np.asarray(m.result)
        reached = codes >= 0                                  # -1: outside the section
        out[name] = {"least": float(np.nanmin(values)), "most": float(np.nanmax(values)),
                     "least_nonzero": float(np.nanmin(np.where(values > 0, values, np.nan))),
                     "points": int(reached.sum()),
                     "over_the_allowable_under_one_load": int(np.sum(values == 0)),
                     "above_range": int(np.sum(reached & np.isnan(values) & (
                         (codes & int(mech.Result.NOT_BRACKETED)) != 0)))}
        mech.plot.plot_section_map(m, "capacity", ax=ax, allowable=allowable, log=True, title=(
            f"(b), {name} (27 N): capacity, section z = 0\n{out[name]['least']:.3g} .. "
            f"{out[name]['most']:.3g} x the load"))
    fig.savefig(path, dpi=120)
    return out


def factor_text(factor, result, max_factor):
    """A load factor for the tables: "> max_factor" where no limit lies within it (the factor is
    NaN and the result `Result.NOT_BRACKETED` alone), the result in words where NaN otherwise."""
    if not np.isnan(factor):
        return f"{factor:.4g}"
    return f"> {max_factor:g}" if result == int(mech.Result.NOT_BRACKETED) else mech.describe(
        result)


def plot_capacity(caps, life, max_factor):
    fig = Figure(figsize=(11, 4.2), layout="constrained")
    ax, bx = fig.subplots(1, 2)
    names = list(caps)
    width = 0.8 / len(LOADS)
    for j, load_name in enumerate(LOADS):
        vals = np.array([caps[n][load_name]["factor"] for n in names])
        above = np.isnan(vals) & np.array([     # no limit within max_factor: drawn at it, hatched
            np.bitwise_or.reduce(caps[n][load_name]["result"]) == int(mech.Result.NOT_BRACKETED)
            for n in names])
        bars = ax.bar(np.arange(len(names)) + (j - 1) * width, np.where(above, max_factor, vals),
                      width, label=load_name)
        for bar, n, up in zip(bars, names, above, strict=True):
            bar.set_hatch("//" if up else None)
            ax.text(bar.get_x() + width / 2, bar.get_height(),
                    ">" if up else caps[n][load_name]["governing"][0],
                    ha="center", va="bottom", fontsize=8)
    ax.axhline(3.0, color="k", ls=":", lw=1, label="3 x")
    ax.set(yscale="log", xticks=range(len(names)), xticklabels=names,
           ylabel="least load factor over the poses", xlabel=(
               "poses in each design's stress-limited workspace;\n" + ", ".join(
                   f"{n}: its fatigue-limited one" for n in CLAIMED if n in names)),
           title=f"Capacity (y: yield first, s: stability first; >: above {max_factor:g})")
    ax.legend(fontsize=8)
    x = np.arange(len(names))
    bx.bar(x - 0.2, [life[n]["stress_limited_volume_mm3"] for n in names], 0.4,
           label="stress-limited (yield / 1.5)")
    bx.bar(x + 0.2, [life[n]["fatigue_limited_volume_mm3"] for n in names], 0.4,
           label=f"fatigue-limited ({LIFE:.0e} cycles)")
    bx.set(xticks=x, xticklabels=names, ylabel="workspace volume (mm^3)",
           title="Workspace under the payload: static and fatigue limits")
    bx.legend(fontsize=8)
    return fig


def main(argv=None):
    parser = cli.parser(__doc__, "results/capacity",
                        "4 poses a design, coarser brackets and rays, OpenSees at home only")
    args = parser.parse_args(argv)
    out = cli.start(args)
    plan = QUICK if args.quick else FULL
    show = not args.no_progress
    t0 = time.perf_counter()
    designs = {"(a)": mech.paper_design("a"), "(b)": mech.paper_design("b"),
               "optimised": committed_study().design,
               "buildable": committed_study(buildable=True).design,
               "buildable, life": life_design()}
    caps = capacities(designs, plan, show)
    (out / "capacity.json").write_text(json.dumps(caps, indent=1))
    life = lives(designs, plan, show)
    (out / "fatigue.json").write_text(json.dumps(life, indent=1))
    plot_capacity(caps, life, plan["max_factor"]).savefig(out / "capacity.png", dpi=120)
    maps = capacity_maps(plan, out / "capacity_map.png", show) if plan["map"] else None
    agreement = None
    if fe.opensees_available():
        agreement = opensees_agreement(plan, show)
        (out / "opensees.json").write_text(json.dumps(agreement, indent=1))
    # a NaN row (OpenSees unconverged) fails the check: np.max keeps it where max() would not
    worst = float(np.max(np.abs([r["relative"] for r in agreement]))) if agreement else None
    failed = agreement is not None and not worst <= OPENSEES_BAR
    rows = []
    for n in designs:
        for load_name in LOADS:
            c = caps[n][load_name]
            every = int(np.bitwise_or.reduce(c["result"]))   # NaN least: no pose bracketed
            rows.append((n, load_name, factor_text(c["factor"], every, plan["max_factor"]),
                         c["governing"], factor_text(c["home_factor"], c["result"][0],
                                                     plan["max_factor"])))
    cli.summary_table("Summary: capacity (least factor over the poses; at home)", rows,
                      ("design", "load", "least factor", "first", "at home"))
    cli.summary_table("Summary: fatigue (cycles from home under 27 N)", [
        (n, life[n]["least_life"], life[n]["fatigue_limited_volume_mm3"],
         life[n]["stress_limited_volume_mm3"]) for n in designs],
        ("design", "least life", f"volume at {LIFE:.0e} (mm^3)", "stress-limited (mm^3)"))
    if agreement:
        cli.summary_table("Summary: OpenSees, (b) twisted: the stability factor", [
            (str(r["pose"][:3]), r["limit"], r["our_factor"], r["our_extrapolated_factor"],
             r["opensees_factor"], r["relative"]) for r in agreement],
            ("pose (mm)", "kind", "ours", "ours extrapolated", "OpenSees", "relative"))
    summary = {"quick": args.quick, "seconds": time.perf_counter() - t0,
               "opensees_worst_relative": worst, "opensees_bar": OPENSEES_BAR, "maps": maps,
               "failed": failed}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    if failed:
        print(f"OpenSees' stability factor differs from ours by {worst:.3g} > {OPENSEES_BAR}")
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
