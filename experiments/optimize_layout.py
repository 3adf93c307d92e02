"""The Pareto front of workspace versus correction magnitude, against NSGA-II and CMA-ES.

Run `python -m experiments.optimize_layout [--quick] [--seed N] [--out results/optimize_layout]`
(the seed is the baselines': NSGA-II's population and CMA-ES's samples).

1. The gradient front: an epsilon-constraint sweep (`optimize.pareto.epsilon_sweep`) from
   structure (b), eps from 1.6 to 0.3 times (b)'s smooth max correction (12 points; 3 quick),
   4 outer iterations of 10 L-BFGS steps per point (quick: 3 of 6).
2. The baselines at equal wall time: pymoo's NSGA-II for as long as the sweep took, and CMA-ES on
   the scalar problem for one eps (that of (b)'s correction) for up to 10 times the gradient
   run's time on it (capped at 60 s quick), both on the same compiled evaluator.
3. Every final design re-evaluated by the fine estimator (`optimize.objectives.FINE`); only the
   feasible, non-dominated ones count. Hypervolume against (0 mm^3, 2 x (b)'s fine max correction).
4. Two chosen designs, (i) the largest workspace with max correction <= (b)'s and (ii) the least
   max correction with workspace >= (b)'s, checked in OpenSees at three poses (where installed).

`--buildable`: the front again with every constraint of a buildable design
(`optimize.objectives.BUILDABLE`: the clearances of `mechanism.analysis.clearance` and the first
natural frequency with the 2.752 kg payload no lower than (b)'s, beside stress, stiffness,
deflection and conditioning) within the bounds from making
(`optimize.parametrization.BUILDABLE_BOUNDS`); the rows name the constraints active at each design
("active_constraints"). `--life CYCLES` and `--capacity FACTOR` (with `--buildable`): the
estimators' optional fatigue life (the claimed region the fatigue-limited workspace for that many
cycles, `Estimator.life_cycles`) and payload capacity (every checking pose carries that multiple
of the 27 N within the allowable, `Estimator.capacity_factor`); (b)'s limits and the certificates
at the same.

Writes pareto.json, summary.json, pareto.png, designs.png (the chosen design beside (b)), the
designs as JSON files (designs/), the sweep's checkpoints (checkpoints/) and history.json; see
experiments/README.md. Exits with status 1 where the quick run does not beat (b) on both
objectives.
"""

import dataclasses
import json
import math
import pathlib
import sys
import time
from typing import NamedTuple

import numpy as np

import mechanism as mech
import mechanism.plot  # noqa: F401
from mechanism import fe
from mechanism.core.progress import progress_bar
from optimize import baselines, certification, objectives, pareto, plot as optimize_plot
from optimize.optimizer import Problem, Settings, optimize
from optimize.parametrization import BOUNDS, BUILDABLE_BOUNDS, Parametrization

from . import cli


FULL = {"points": 12, "settings": Settings(outer=4, inner_steps=10), "cma_cap_s": None,
        "nsga_rescored": 24, "compile_in_budget": True}
QUICK = {"points": 3, "settings": Settings(outer=3, inner_steps=6), "cma_cap_s": 30.0,
         "nsga_rescored": 8, "compile_in_budget": False}
FIDELITY_POSES = ((0.5, 0.2), (0.9, 0.6), (0.9, 1.3))   # (fraction of a boundary ray, polar angle)


POSE_DEPENDENT = {"stress", "condition", "first_frequency", "strut_stress", "pose_stiffness",
                  *(f"clearance_{n}" for n in mech.clearance.FIELDS if n != "carriage")}
"""The loop's constraints that depend on the pose: a buildable row's certificate decides them
(`optimize.certification.certify`), the fine estimator the rest."""


def fine_report(design, s: "Setting", name=None):
    """`objectives.report` at the setting's fine estimator and limits (the pareto.json keys),
    with the loop estimator's workspace and corrections beside it; for the buildable problem also
    the certificate (`certification.certify`: "certificate", "certified_margins"), and
    "feasible" is then the certificate's and the fine estimator's design-only constraints'."""
    loop = objectives.evaluate(design, s.problem.estimator, active=s.problem.active)
    row = {**objectives.report(design, s.fine_limits, s.fine),
           "loop_workspace_mm3": float(loop.workspace),
           "loop_smooth_max_correction_mm": float(loop.smooth_max_correction),
           "loop_max_correction_mm": float(loop.max_correction)}
    if s.certified is not None:
        t0 = time.perf_counter()
        try:
            cert = certification.certify(design, s.certified_limits, s.certified, name=name)
        except ValueError as e:                  # an empty region: nothing to certify
            print(f"  not certified {name}: {e}", flush=True)
            row.update(fine_feasible=row["feasible"], feasible=False, certificate={
                "error": str(e)}, certified_worst="empty region", certified_margin=-math.inf)
            return row
        CERTIFICATION_S.append(time.perf_counter() - t0)
        m = objectives.evaluate(design, s.fine)
        g = np.asarray(objectives.constraints(m, s.fine_limits, s.fine.gaps,
                                              objectives.strut_allowable(design)))
        names = objectives.constraint_names(design, s.fine)
        design_only = [v for n, v in zip(names, g, strict=True) if n not in POSE_DEPENDENT]
        row.update(fine_feasible=row["feasible"], certificate=cert.as_dict(),
                   first_frequency_Hz=cert.values.get("first_frequency"),
                   feasible=bool(m.converged) and cert.feasible
                   and bool(np.all(np.asarray(design_only) <= objectives.FEASIBLE_TOL)),
                   certified_worst=cert.worst_constraint,
                   certified_margin=cert.margins[cert.worst_constraint])
        print(f"  certified {name}: {'feasible' if row['feasible'] else 'infeasible'}, worst "
              f"{cert.worst_constraint} margin {row['certified_margin']:.4f} "
              f"({cert.seconds:.0f} s)", flush=True)
    return row


CERTIFICATION_S = []
"""Wall time of each certification of this run, s."""
GRADIENT_CERTIFICATION_S = [0.0]
"""The part of it spent on the gradient sweep's rows, s."""


def estimator_agreement(rows):
    """How the loop estimator's workspace and max correction compare with the fine ones over
    feasible designs: median and worst of loop / fine."""
    rows = [r for r in rows if r["feasible"]]
    if not rows:
        return None
    out = {}
    for name, loop, fine in (("workspace", "loop_workspace_mm3", "workspace_mm3"),
                             ("max_correction", "loop_max_correction_mm", "max_correction_mm"),
                             ("smooth_max_correction", "loop_smooth_max_correction_mm",
                              "max_correction_mm")):
        # a design with no workspace or no correction at the fine estimator has no ratio
        ratio = np.array([r[loop] / r[fine] for r in rows if r[fine] > 0])
        if not len(ratio):
            continue
        out[name] = {"median_loop_over_fine": float(np.median(ratio)),
                     "min": float(ratio.min()), "max": float(ratio.max()),
                     "designs": int(len(ratio))}
    return out


def _save(design, folder, name):
    path = folder / f"{name}.json"
    mech.save_design(design, path)
    return str(path.relative_to(folder.parent))


def fidelity(design, label, modal=False):
    """Our inverse inputs applied in OpenSees at three poses of the design's workspace: the max
    error ratio of the achieved pose (`fe.error_ratio`); with `modal`, also OpenSees' first
    twelve frequencies there with the 2.752 kg payload (`fe.opensees_modes`) against ours in
    the same model (`mech.PLAIN_COROTATIONAL`): their largest relative difference."""
    if not fe.opensees_available():
        return {"skipped": "openseespy not installed"}
    ws = mech.workspace.stress_limited_workspace(design, objectives.load_wrench(),
                                                 objectives.allowable_stress(design),
                                                 n_theta=6, n_phi=12, n_samples=6)
    dirs, radii = np.asarray(ws.directions), np.asarray(ws.radii)
    rows = []
    for fraction, polar in FIDELITY_POSES:
        k = int(np.argmin(np.abs(np.arccos(dirs[:, 2]) - polar) - 1e-3 * radii))
        pose = np.concatenate([fraction * radii[k] * dirs[k], np.zeros(3)])
        ours = mech.solve_inverse(design, pose, objectives.load_wrench(),
                                  model=mech.PLAIN_COROTATIONAL)
        sol = fe.opensees_forward(design, np.asarray(ours.inputs), np.asarray(
            objectives.load_wrench()))
        ratio = fe.error_ratio(sol.pose, pose, float(design.platform_radius)) \
            if sol.converged else None
        rows.append({"pose": pose.tolist(), "ours_converged": bool(ours.converged),
                     "opensees_converged": bool(sol.converged), "max_error_ratio": ratio})
        if modal:
            m = mech.modes_at(design, ours, objectives.PAYLOAD_KG)
            theirs = fe.opensees_modes(design, np.asarray(ours.inputs),
                                       np.asarray(objectives.load_wrench()), objectives.PAYLOAD_KG)
            f = np.asarray(m.frequencies_hz)
            rows[-1]["max_frequency_difference"] = float(np.max(np.abs(
                theirs.frequencies_hz / f - 1))) if theirs.converged else None
        print(f"  OpenSees at {label} pose {np.round(pose[:3], 3)} mm: max error ratio "
              f"{ratio if ratio is None else f'{ratio:.2e}'}")
    ratios = [r["max_error_ratio"] for r in rows]
    worst = None if None in ratios else max(ratios)
    out = {"rows": rows, "max_error_ratio": worst,
           "within_1e-3": worst is not None and worst <= 1e-3}
    if modal:
        diffs = [r["max_frequency_difference"] for r in rows]
        out["max_frequency_difference"] = None if None in diffs else max(diffs)
        out["frequencies_within_1%"] = None not in diffs and max(diffs) <= 0.01
    return out


class Setting(NamedTuple):
    """The study's starting point: the paper's designs, the problem from (b), its correction."""

    a: object
    b: object
    par: Parametrization
    limits: objectives.Limits
    problem: Problem
    c_ref: float          # (b)'s smooth max correction at the loop estimator, mm
    u_b: np.ndarray
    fine: objectives.Estimator
    fine_limits: objectives.Limits
    certified: objectives.Estimator | None = None       # the certification's (buildable)
    certified_limits: objectives.Limits | None = None


def setting(buildable: bool = False, gaps=None, life: float = 0.0,
            capacity: float = 0.0) -> Setting:
    """The problem of step 1, from (b) at the loop estimator; `buildable`: with every constraint
    of a buildable design (`objectives.BUILDABLE`: clearances, the first frequency with the
    2.752 kg payload no lower than (b)'s) and the bounds from making
    (`parametrization.BUILDABLE_BOUNDS`); `gaps`: {clearance field: least gap, mm} replacing
    `mechanism.analysis.clearance.Gaps`' defaults (a relaxed limit's study); `life` (cycles) and
    `capacity` (payload multiple): `Estimator.life_cycles` and `Estimator.capacity_factor` of
    every estimator (0: none)."""
    b, a = mech.paper_design("b"), mech.paper_design("a")
    par = Parametrization(b, bounds=dict(BUILDABLE_BOUNDS if buildable else BOUNDS))
    certified = certified_limits = None
    if buildable:
        loop, certified = objectives.BUILDABLE, certification.CERTIFIED
        fine = dataclasses.replace(objectives.FINE, clearances=True, pose_stiffness=True)
        if gaps:
            least = loop.gaps._replace(**gaps)
            loop, certified, fine = (dataclasses.replace(e, gaps=least)
                                     for e in (loop, certified, fine))
        if life or capacity:
            loop, certified, fine = (dataclasses.replace(e, life_cycles=life,
                                                         capacity_factor=capacity)
                                     for e in (loop, certified, fine))
        t0 = time.perf_counter()
        limits = fine_limits = certified_limits = certification.certified_limits(b, certified)
        print(f"(b) certified: first frequency >= {limits.min_frequency:.2f} Hz, platform "
              f"stiffness >= {limits.min_pose_stiffness:.1f} N/mm over its region "
              f"({time.perf_counter() - t0:.0f} s)")
    else:
        loop, fine = objectives.LOOP, objectives.FINE
        limits = objectives.reference_limits(estimator=loop)
        fine_limits = objectives.reference_limits(estimator=fine)
    loop_b = objectives.evaluate(b, loop)
    c_ref = float(loop_b.smooth_max_correction)
    print(f"(b), loop estimator ({loop.rays} rays): workspace "
          f"{float(loop_b.workspace):.1f} mm^3, smooth max correction {1e3 * c_ref:.2f} um; "
          f"limits {limits}")
    return Setting(a, b, par, limits, Problem(par, limits, float(loop_b.workspace), loop),
                   c_ref, par.from_design(b), fine, fine_limits, certified, certified_limits)


def gradient_front(s: Setting, plan, progress, out):
    """Step 1: the epsilon-constraint sweep from (b); (eps, the sweep)."""
    eps = pareto.default_eps(s.c_ref, plan["points"], *plan.get("eps_range", (1.6, 0.3)))
    sweep = pareto.epsilon_sweep(s.problem, s.u_b, eps, plan["settings"], progress=progress,
                                 checkpoint_folder=out / "checkpoints")
    print(f"gradient sweep: {len(eps)} points, {sweep.evaluations} evaluations, "
          f"{sweep.wall_s:.1f} s")
    return eps, sweep


def equal_time_baselines(s: Setting, sweep, plan, progress, seed):
    """Step 2: the gradient run at eps = (b)'s correction, then NSGA-II for the sweep's time and
    CMA-ES on that scalar problem; (the single run, its wall time, NSGA-II's, CMA-ES's)."""
    t0 = time.perf_counter()
    single = optimize(s.problem, s.u_b, s.c_ref, plan["settings"], progress=progress,
                      label="gradient at eps = (b)")
    single_wall = time.perf_counter() - t0
    cma_budget = 10 * single_wall if plan["cma_cap_s"] is None else min(
        10 * single_wall, plan["cma_cap_s"])
    # quick: the budgets leave out the gradient's compile (its first step), which would be most
    # of them; the full run gives NSGA-II the sweep's whole wall time, compile included
    first_step = sweep.runs[0].history[0]["seconds"] if sweep.runs[0].history else 0.0
    nsga_budget = sweep.wall_s if plan["compile_in_budget"] else sweep.wall_s - first_step
    nsga = baselines.nsga2(s.problem, budget_s=nsga_budget, u0=s.u_b, seed=seed + 1)
    cma = baselines.cmaes(s.problem, s.c_ref, s.u_b, budget_s=cma_budget,
                          target=single.objective, seed=seed + 1)
    print(f"NSGA-II: {len(nsga.u)} evaluations in {nsga_budget:.0f} s; CMA-ES: {len(cma.u)} "
          f"evaluations in at most {cma_budget:.0f} s")
    return single, single_wall, nsga, cma


def fine_rescoring(s: Setting, eps, sweep, nsga, cma, plan, progress, out):
    """Step 3: every final design at the fine estimator, saved under designs/; the rows by
    method ("gradient", "nsga2", "cmaes")."""
    points = {"gradient": [], "nsga2": [], "cmaes": []}
    for k, run in enumerate(progress_bar(sweep.runs, progress, desc="fine re-scoring (sweep)")):
        d = s.par.to_design(run.u)
        points["gradient"].append({"design_file": _save(d, out / "designs", f"gradient_{k:02d}"),
                                   "eps_mm": float(eps[k]), "loop_feasible": run.feasible,
                                   **fine_report(d, s, f"gradient_{k:02d}")})
    GRADIENT_CERTIFICATION_S[0] = float(sum(CERTIFICATION_S))
    nu, nf, ng, nok, _ = nsga.arrays()
    good = nok & np.all(ng <= 0, axis=1) if len(nu) else np.zeros(0, bool)
    candidates = np.flatnonzero(good)
    if len(candidates):
        loop_points = np.c_[-nf[candidates, 0], nf[candidates, 1]]
        keep = pareto.non_dominated(loop_points)
        candidates = candidates[keep[np.linspace(0, len(keep) - 1, min(len(keep), plan[
            "nsga_rescored"])).round().astype(int)]]
    for j, i in enumerate(progress_bar(candidates, progress, desc="fine re-scoring (NSGA-II)")):
        d = s.par.to_design(nu[i])
        points["nsga2"].append({"design_file": _save(d, out / "designs", f"nsga2_{j:02d}"),
                                **fine_report(d, s, f"nsga2_{j:02d}")})
    best = baselines.feasible_best(cma, s.c_ref)
    if best is not None:
        d = s.par.to_design(cma.u[best])
        points["cmaes"].append({"design_file": _save(d, out / "designs", "cmaes"),
                                **fine_report(d, s, "cmaes")})
    return points


def fronts_and_hypervolumes(points, reference_correction):
    """The feasible non-dominated rows of each method and their hypervolumes (mm^3 mm)."""
    fronts, hv = {}, {}
    for method, rows in points.items():
        ok = [r for r in rows if r["feasible"]]
        xy = np.array([[r["workspace_mm3"], r["max_correction_mm"]] for r in ok]).reshape(-1, 2)
        keep = pareto.non_dominated(xy) if len(xy) else []
        fronts[method] = [ok[i] for i in keep]
        hv[method] = pareto.hypervolume(xy, reference_correction)
    return fronts, hv


def chosen_designs(front, fine_b, out, modal=False):
    """Step 4: the two chosen designs of the gradient front and their OpenSees check (static;
    with `modal`, the frequencies too)."""
    wide = [r for r in front if r["max_correction_mm"] <= fine_b["max_correction_mm"]]
    precise = [r for r in front if r["workspace_mm3"] >= fine_b["workspace_mm3"]]
    chosen = {"largest workspace, correction <= (b)":
              max(wide, key=lambda r: r["workspace_mm3"]) if wide else None,
              "least correction, workspace >= (b)":
              min(precise, key=lambda r: r["max_correction_mm"]) if precise else None}
    checks = {name: fidelity(mech.load_design(out / row["design_file"]), name, modal)
              for name, row in chosen.items() if row is not None}
    return chosen, checks


def main(argv=None):
    parser = cli.parser(__doc__, "results/optimize_layout", "3 front points, short baselines")
    parser.add_argument("--buildable", action="store_true", help=(
        "every constraint of a buildable design (clearances, first frequency >= (b)'s with "
        "the 2.752 kg payload) and the bounds from making"))
    parser.add_argument("--points", type=int, default=None, help=(
        "front points of the sweep (default: the plan's, 12; 3 quick)"))
    parser.add_argument("--steps", type=int, nargs=2, default=None, metavar=("OUTER", "INNER"),
                        help="outer iterations and L-BFGS steps per point (default 4 10; 3 6 quick)")
    parser.add_argument("--eps-range", type=float, nargs=2, default=None, metavar=("HIGH", "LOW"),
                        help="the sweep's bounds as multiples of (b)'s correction (default 1.6 0.3)")
    parser.add_argument("--gap", action="append", default=[], metavar="FIELD=MM", help=(
        "a least clearance other than the default (--buildable), e.g. limb_platform=1.5"))
    parser.add_argument("--no-baselines", action="store_true", help=(
        "the gradient sweep alone (no NSGA-II, CMA-ES): a relaxed limit's study"))
    parser.add_argument("--life", type=float, default=0.0, metavar="CYCLES", help=(
        "a fatigue life the claimed region must last (--buildable), e.g. 1e9"))
    parser.add_argument("--capacity", type=float, default=0.0, metavar="FACTOR", help=(
        "a payload multiple every checking pose must carry (--buildable), e.g. 3"))
    args = parser.parse_args(argv)
    gaps = {}
    for item in args.gap:
        field, _, value = item.partition("=")
        if field not in mech.clearance.FIELDS or not value:
            parser.error(f"--gap takes FIELD=MM with FIELD one of {mech.clearance.FIELDS}, "
                         f"got {item!r}")
        gaps[field] = float(value)
    if gaps and not args.buildable:
        parser.error("--gap needs --buildable")
    if (args.life or args.capacity) and not args.buildable:
        parser.error("--life and --capacity need --buildable")
    if args.life and not (math.isfinite(args.life) and args.life >= 1e3):
        parser.error(f"--life must be a finite life >= 1e3 cycles, got {args.life}")
    if args.capacity and not (math.isfinite(args.capacity) and args.capacity > 0):
        parser.error(f"--capacity must be a positive payload multiple, got {args.capacity}")
    if args.points is not None and args.points < 2:
        parser.error(f"--points must be at least 2, got {args.points}")
    if args.steps is not None and min(args.steps) < 1:
        parser.error(f"--steps must be positive, got {args.steps}")
    mech.batching.use_cpu_cores()   # one device per core, where the CPU backend has not started
    mech.enable_compilation_cache()   # on by default in experiments (HEXAFLEX_CACHE_DIR)
    out = pathlib.Path(args.out)
    (out / "designs").mkdir(parents=True, exist_ok=True)
    plan = dict(QUICK if args.quick else FULL)
    if args.points is not None:
        plan["points"] = args.points
    if args.buildable and not args.quick:      # each re-scored row is certified: ~30 s each
        plan.update(nsga_rescored=12, cma_cap_s=120.0)
    if args.eps_range is not None:
        plan["eps_range"] = tuple(args.eps_range)
    if args.steps is not None:
        plan["settings"] = dataclasses.replace(plan["settings"], outer=args.steps[0],
                                               inner_steps=args.steps[1])
    progress = not args.no_progress
    t_start = time.perf_counter()

    s = setting(args.buildable, gaps, args.life, args.capacity)
    eps, sweep = gradient_front(s, plan, progress, out)
    if args.no_baselines:
        single, single_wall = sweep.runs[0], 0.0
        nsga, cma = baselines.Evaluated(), baselines.Evaluated()
    else:
        single, single_wall, nsga, cma = equal_time_baselines(s, sweep, plan, progress,
                                                              args.seed)
    points = fine_rescoring(s, eps, sweep, nsga, cma, plan, progress, out)
    fine_b, fine_a = fine_report(s.b, s, "paper (b)"), fine_report(s.a, s, "paper (a)")
    reference_correction = 2.0 * fine_b["max_correction_mm"]
    fronts, hv = fronts_and_hypervolumes(points, reference_correction)
    chosen, fidelity_rows = chosen_designs(fronts["gradient"], fine_b, out, args.buildable)

    summary, main_row = summarise(s, args, sweep, single, single_wall, nsga, cma, points, fronts,
                                  hv, chosen, fidelity_rows, fine_a, fine_b, out, t_start)
    summary["steps"] = [plan["settings"].outer, plan["settings"].inner_steps]
    if args.buildable:
        summary["evaluation_cost"] = evaluation_cost(s)
    write_outputs(out, summary, points, fronts, eps, sweep, fine_a, fine_b, s.b, main_row)
    _summary_table(summary, fine_b)
    if args.quick and not summary["goals"]["beats_b_on_both"]:
        print("the quick run did not beat (b) on both objectives", file=sys.stderr)
        return 1
    return 0


def evaluation_cost(s: Setting, repeats: int = 5):
    """One evaluation (value and gradient) of the plain problem and of this run's loop problem
    at (b), warm medians on this machine in this run (`experiments.design_cost.cost`), s, and
    their ratio (the goal: at most 3)."""
    from .design_cost import cost

    plain = cost(objectives.LOOP, repeats)
    loop = cost(s.problem.estimator, repeats, s.limits)
    return {"plain_s": plain["value_and_gradient_s"], "loop_s": loop["value_and_gradient_s"],
            "ratio": loop["value_and_gradient_s"] / plain["value_and_gradient_s"],
            "plain": plain, "loop": loop}


def summarise(s: Setting, args, sweep, single, single_wall, nsga, cma, points, fronts, hv,
              chosen, fidelity_rows, fine_a, fine_b, out, t_start):
    """summary.json's dict (experiments/README.md) and the row of the design it reports."""
    main_row = chosen["largest workspace, correction <= (b)"] or (
        fronts["gradient"][-1] if fronts["gradient"] else None)
    keys = ("workspace_mm3", "max_correction_mm", "rms_correction_mm", "max_hinge_stress_MPa")
    best = baselines.feasible_best(cma, s.c_ref)
    reference_correction = 2.0 * fine_b["max_correction_mm"]
    summary = {
        "design_file": main_row["design_file"] if main_row else None,
        **{k: (main_row[k] if main_row else None) for k in keys},
        "allowable_stress_MPa": s.limits.allowable,
        "baselines": {"a": {k: fine_a[k] for k in keys}, "b": {k: fine_b[k] for k in keys}},
        "hypervolume": hv, "hypervolume_reference": [0.0, reference_correction],
        "wall_s": {"gradient": sweep.wall_s, "nsga2": float(nsga.seconds[-1]) if nsga.seconds
                   else 0.0, "cmaes": float(cma.seconds[-1]) if cma.seconds else 0.0,
                   "gradient_single_eps": single_wall, "total": time.perf_counter() - t_start,
                   **({"exchange": s.problem.exchange_s,
                       "certification": float(sum(CERTIFICATION_S)),
                       "gradient_certification": GRADIENT_CERTIFICATION_S[0],
                       "certification_per_row": float(np.median(CERTIFICATION_S))}
                      if CERTIFICATION_S else {})},
        "evaluations": {"gradient": sweep.evaluations, "nsga2": len(nsga.u),
                        "cmaes": len(cma.u), "gradient_single_eps": single.evaluations},
        "cmaes_vs_gradient": {
            "eps_mm": s.c_ref, "gradient_objective": single.objective,
            "gradient_feasible": single.feasible,
            "cmaes_best_objective": (float(cma.objectives[best][0]) if best is not None
                                     else None),
            "cmaes_time_to_gradient_optimum_s": baselines.time_to_reach(
                cma, single.objective, s.c_ref)},
        "chosen": chosen, "fidelity": fidelity_rows,
        "estimator_agreement": estimator_agreement(
            [r for rows in points.values() for r in rows] + [fine_a, fine_b]),
        "goals": goals(chosen, fine_b, fronts["gradient"]),
        "certified_feasible": {m: [sum(bool(r["feasible"]) for r in rows), len(rows)]
                               for m, rows in points.items()} if args.buildable else None,
        "quick": args.quick, "buildable": args.buildable, "points": len(sweep.runs),
        "loop_estimator": s.problem.estimator.__dict__, "fine_estimator": s.fine.__dict__,
        "paper_poses_max_correction_mm": {
            "b": float(objectives.paper_pose_corrections(s.b)[0].max()),
            **({"chosen": float(objectives.paper_pose_corrections(mech.load_design(
                out / main_row["design_file"]))[0].max())} if main_row else {})},
    }
    return summary, main_row


def write_outputs(out, summary, points, fronts, eps, sweep, fine_a, fine_b, b, main_row):
    """pareto.json, summary.json, history.json, pareto.png and designs.png in `out`."""
    pareto_rows = [{**{k: r[k] for k in ("design_file", "workspace_mm3", "max_correction_mm",
                                          "rms_correction_mm", "max_hinge_stress_MPa",
                                          "min_stiffness", "feasible")},
                    **{k: v for k, v in r.items() if k in ("active_constraints", "fine_feasible")
                       or k.startswith(("clearance_", "first_frequency", "certified_"))},
                    **({"certified_margins": r["certificate"].get("margins")}
                       if "certificate" in r else {}), "method": method}
                   for method, rows in points.items() for r in rows]
    (out / "pareto.json").write_text(json.dumps(pareto_rows, indent=1))
    (out / "summary.json").write_text(json.dumps(summary, indent=1, default=_json))
    (out / "history.json").write_text(json.dumps(
        [{"eps_mm": float(e), "history": r.history} for e, r in zip(eps, sweep.runs,
                                                                      strict=True)],
        default=_json))
    _plot_front(points, fronts, fine_a, fine_b, out / "pareto.png")
    if main_row:
        best_design = mech.load_design(out / main_row["design_file"])
        fig = mech.plot.plot_designs({"(b)": b, "chosen": best_design},
                                     {"(b)": _note(fine_b), "chosen": _note(main_row)})
        fig.savefig(out / "designs.png", dpi=110)


def _summary_table(summary, fine_b):
    g, hv = summary["goals"], summary["hypervolume"]
    table = [("chosen design", summary["design_file"]),
             ("workspace: chosen / (b)", f"{summary['workspace_mm3']:.0f} / "
              f"{fine_b['workspace_mm3']:.0f} mm^3" if summary["workspace_mm3"] else None),
             ("max correction: chosen / (b)", f"{1e3 * summary['max_correction_mm']:.1f} / "
              f"{1e3 * fine_b['max_correction_mm']:.1f} um" if summary["max_correction_mm"]
              else None),
             ("workspace ratio at correction <= (b)", g["workspace_ratio_at_correction_le_b"]),
             ("correction ratio at workspace >= (b)", g["correction_ratio_at_workspace_ge_b"]),
             ("beats (b) on both objectives", g["beats_b_on_both"])]
    table += [(f"hypervolume, {m}", v) for m, v in hv.items()]
    if "evaluation_cost" in summary:
        c = summary["evaluation_cost"]
        table += [("evaluation (value + gradient): loop / plain",
                   f"{c['loop_s']:.3f} / {c['plain_s']:.3f} s = {c['ratio']:.2f} x")]
        w = summary["wall_s"]
        table += [("plan + its certification", f"{w['gradient'] + w['gradient_certification']:.0f} s"),
                  ("workspace ratio at half (b)'s correction",
                   g["workspace_ratio_at_half_b_correction"])]
        table += [(f"certified feasible, {m}", f"{k} of {n}")
                  for m, (k, n) in summary["certified_feasible"].items()]
    table += [(f"wall time, {k}", f"{v:.0f} s") for k, v in summary["wall_s"].items()]
    cli.summary_table("Summary: the Pareto front (fine estimator)", table)


def goals(chosen, fine_b, front=()):
    """The optimiser's goals against (b) (a larger workspace at no more correction, less
    correction at no less workspace), measured at the fine estimator; and the buildable
    study's: the largest workspace at half (b)'s correction, over (b)'s (goal >= 1; and >= 3
    at (b)'s correction)."""
    wide = chosen["largest workspace, correction <= (b)"]
    precise = chosen["least correction, workspace >= (b)"]
    half = [r for r in front if r["max_correction_mm"] <= 0.5 * fine_b["max_correction_mm"]]
    return {
        "workspace_ratio_at_half_b_correction": max(r["workspace_mm3"] for r in half)
        / fine_b["workspace_mm3"] if half else None,
        "workspace_ratio_at_correction_le_b": wide["workspace_mm3"] / fine_b["workspace_mm3"]
        if wide else None,
        "correction_ratio_at_workspace_ge_b": precise["max_correction_mm"]
        / fine_b["max_correction_mm"] if precise else None,
        "beats_b_on_both": bool(wide) and wide["workspace_mm3"] > fine_b["workspace_mm3"]
        and wide["max_correction_mm"] < fine_b["max_correction_mm"],
    }


def _note(row):
    return (f"workspace {row['workspace_mm3']:.0f} mm$^3$, max correction "
            f"{1e3 * row['max_correction_mm']:.1f} um, peak hinge {row['max_hinge_stress_MPa']:.0f}"
            " MPa")


def _json(x):
    if isinstance(x, np.generic | np.ndarray):
        return np.asarray(x).tolist()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    raise TypeError(type(x))


_METHODS = {"gradient": "gradient (epsilon sweep)", "nsga2": "NSGA-II", "cmaes": "CMA-ES (one eps)"}


def _plot_front(points, fronts, fine_a, fine_b, path):
    fig = optimize_plot.plot_front(
        {_METHODS[m]: rows for m, rows in points.items()},
        {"paper (a)": fine_a, "paper (b)": fine_b},
        {_METHODS["gradient"]: fronts.get("gradient")},
        title="Workspace versus correction magnitude, 27 N (fine estimator)")
    fig.savefig(path, dpi=110)


if __name__ == "__main__":
    sys.exit(main())
