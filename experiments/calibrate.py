"""Calibrating built machines on a bench of another code: the model fitted to measured poses.

Run `python -m experiments.calibrate [--quick] [--seed N] [--layout a|b|both] [--bench
opensees|fine|both] [--machines N] [--out results/calibrate]`.

For each layout and each of `machines` machines (quick: 1 of (b)):
1. The machine: deviations drawn from the tolerance table (`tolerance.draw`,
   `tolerance.built_machine`: base and platform points, hinge and strut lengths, slider
   directions, hinge radius, moduli), each hinge's own radius error (uniform within the hinge
   radius tolerance), the sliders' zero offsets uniform in +-0.02 mm, and a bench whose
   metrology and target frames are off by up to 0.05 mm and 0.5 mrad
   (`calibration.measured_poses`).
2. The bench, in another code than the model fitted:
   - "opensees": the machine drawn in OpenSees (`measurements.simulate(bench="opensees")`:
     Euler-Bernoulli corotational beams, 8 elements per hinge and 2 per strut, the as-built
     geometry, each hinge at its own radius);
   - "fine": the toolkit's own model at 8 elements per hinge (Timoshenko), beside it.
   At each pose the commanded inputs are the drawing's compliant inverse under the paper's 27 N;
   the reading is the bench's pose through its frames plus noise (20 nm, 0.1 urad per axis).
3. Poses over the whole stress-limited workspace (every hinge below the allowable stress) with
   rotations within +-3 mrad: `train` chosen D-optimally (`calibration_poses`, on the drawing,
   among `candidates` such poses, for `calibration.BENCH`), `held_out` more drawn apart.
4. Calibrations from the drawing (`mechanism.calibrate`): rigid (the geometry and the frames), the
   compliant default (`calibration.COMPLIANT`), and the model chosen by `select_model` among
   `calibration.CANDIDATES` with Timoshenko and Euler-Bernoulli elements (criterion BIC; the full
   run also `COMPLIANT` against `BENCH` by 4-fold cross-validation on the first layout's first
   machine, Euler-Bernoulli; quick:
   `calibration.BENCH` with either element theory, the OpenSees bench only).
5. Held-out RMS per axis over the noise; for the chosen model the curve of held-out error
   against the number of D-optimal poses (the fewest that reach the goal, 1.5 x the noise).

Writes summary.json and calibration.png; see experiments/README.md. Exits with status 1 where
the chosen model's held-out RMS is above 1.5 x the noise per axis on a bench (the toolkit's
calibration goal; a perfect model of 72 free parameters fitted to 240 residuals predicts at about
sqrt(1 + 72 / 240) = 1.14 x, and pure noise over 120 samples per axis group scatters by some 6 %),
or the rigid one's is not. CI runs `--quick` (one machine of (b) on the OpenSees bench): the
calibration on another code's bench is checked there, not in a test of its own.
"""

import dataclasses
import json
import time

import numpy as np
from matplotlib.figure import Figure

import mechanism as mech
from mechanism import calibration as cal, fe, measurements as ms, tolerance
from mechanism.core.progress import progress_bar
from optimize.objectives import allowable_stress

from . import cli


FULL = {"layouts": ("a", "b"), "machines": 2, "train": 40, "held_out": 40, "candidates": 300,
        "curve": (12, 20, 30, 40), "cv": True, "benches": ("opensees", "fine"),
        "select_from": cal.CANDIDATES,
        "beam_models": (mech.BeamModel(), mech.BeamModel(shear=False))}
QUICK = {"layouts": ("b",), "machines": 1, "train": 40, "held_out": 40, "candidates": 150,
         "curve": (), "cv": False, "benches": ("opensees",), "select_from": (cal.BENCH,),
         "beam_models": (mech.BeamModel(), mech.BeamModel(shear=False))}
FINE = {"elements_per_hinge": 8, "elements_per_strut": 2}
GOAL = 1.5                      # held-out RMS per axis over the noise
OFFSET = 0.02                   # mm, the sliders' zero offsets (+-)
FRAME_ERROR = (0.05, 5e-4)      # mm, rad: the bench frames' errors (+-)
MAX_ROTATION = 0.003            # rad
BOX = 8.0                       # mm: candidates drawn in +-BOX, kept inside the stress limit


def workspace_poses(design, n, rng, load):
    """n poses of the stress-limited workspace (every hinge and strut below its allowable under
    `load`, inputs within the strokes) with rotations within +-MAX_ROTATION, and the drawing's
    compliant inverse there (the commanded inputs)."""
    limit = float(allowable_stress(design))
    strut = float(design.strut_material.yield_strength) / 1.5
    poses, inputs = [], []
    while sum(len(p) for p in poses) < n:
        draw = mech.workspace.random_poses(design, 4 * n, rng, max_translation=BOX,
                                           max_rotation=MAX_ROTATION)
        eq = mech.solve_inverse(design, draw, load)
        ok = (np.asarray(eq.converged) & (np.asarray(eq.hinge_stress).max(axis=(1, 2)) <= limit)
              & (np.asarray(eq.strut_stress).max(axis=1) <= strut)
              & np.all(np.asarray(mech.within_stroke(design, eq.inputs)), axis=1))
        poses.append(draw[ok])
        inputs.append(np.asarray(eq.inputs)[ok])
    return np.concatenate(poses)[:n], np.concatenate(inputs)[:n]


def built(drawing, deviations, rng):
    """A machine of the tolerance table, each hinge at its own radius, its sliders' offsets; its
    bench frames (metrology, target)."""
    machine = tolerance.random_machine(dataclasses.replace(drawing, **FINE), deviations, rng,
                                       slider_offset=OFFSET)
    return machine, ms.random_frames(rng, *FRAME_ERROR)


def plot(results, path):
    fig = Figure(figsize=(10, 3.8), layout="constrained")
    ax_bar = fig.add_subplot(1, 2, 1)
    ax_curve = fig.add_subplot(1, 2, 2)
    labels, values, colours = [], [], []
    for key, res in results.items():
        for k, (name, row) in enumerate(res["rows"].items()):
            labels.append(f"{key}\n{name}")
            values.append((row["position"], row["rotation"]))
            colours.append(f"C{k}")
    x = np.arange(len(labels))
    values = np.array(values)
    ax_bar.bar(x - 0.2, values[:, 0], 0.4, color=colours, label="position")
    ax_bar.bar(x + 0.2, values[:, 1], 0.4, color=colours, alpha=0.5, label="rotation")
    ax_bar.axhline(GOAL, color="k", ls="--", lw=0.8, label=f"{GOAL:g} x noise")
    ax_bar.set_yscale("log")
    ax_bar.set_xticks(x, labels, rotation=90, fontsize=6)
    ax_bar.set_ylabel("held-out RMS per axis / noise")
    ax_bar.legend(fontsize=7)
    for key, res in results.items():
        if res["curve"]:
            n = [c["n"] for c in res["curve"]]
            ax_curve.plot(n, [c["position"] for c in res["curve"]], "o-", label=f"{key} position")
            ax_curve.plot(n, [c["rotation"] for c in res["curve"]], "s--",
                          label=f"{key} rotation")
    ax_curve.axhline(GOAL, color="k", ls="--", lw=0.8)
    ax_curve.set_yscale("log")
    ax_curve.set_xlabel("D-optimal poses measured")
    ax_curve.set_ylabel("held-out RMS per axis / noise")
    ax_curve.set_title("the chosen model", fontsize=9)
    if ax_curve.lines[1:]:
        ax_curve.legend(fontsize=7)
    fig.suptitle("calibration on a bench of another code: prediction of held-out poses")
    fig.savefig(path, dpi=120)


def run_layout(layout, cfg, benches, rng, progress):
    """Every machine of one layout on every bench: the table rows, the curve, the selections."""
    drawing = mech.paper_design(layout)
    load = mech.reference.paper_load()
    cand_poses, _ = workspace_poses(drawing, cfg["candidates"], rng, load)
    chosen = cal.calibration_poses(drawing, cfg["train"], candidates=cand_poses, load=load,
                                   free=cal.BENCH)
    held_poses, held_inputs = workspace_poses(drawing, cfg["held_out"], rng, load)
    deviations = tolerance.draw(cfg["machines"], seed=int(rng.integers(1 << 31)))
    out = {}
    for bench in benches:
        errors, machines, selections, curve_errors = {}, [], [], {}
        for k in progress_bar(range(cfg["machines"]), progress, desc=f"({layout}) {bench}"):
            machine, frames = built(drawing, deviations[k], rng)
            kind = "opensees" if bench == "opensees" else "model"
            train = ms.simulate(machine, chosen.inputs, load, rng, kind, *frames)
            held = ms.simulate(machine, held_inputs, load, rng, kind, *frames)
            t = time.perf_counter()
            fits = {"rigid": cal.calibrate(drawing, train, cal.GEOMETRIC + cal.FRAMES,
                                           model="rigid"),
                    "compliant default": cal.calibrate(drawing, train)}
            selection = cal.select_model(drawing, train, cfg["select_from"],
                                         beam_models=cfg["beam_models"])
            fits["selected"] = selection.calibration
            seconds = time.perf_counter() - t
            errors.setdefault("drawing", []).append(tolerance.pose_errors(
                drawing, mech.solve_forward(drawing, held.inputs, load).pose, held.poses))
            for name, fit in fits.items():
                errors.setdefault(name, []).append(tolerance.pose_errors(
                    drawing, fit.predict(held.inputs, load), held.poses))
            entry = {"seconds": seconds, "selection": selection.summary().splitlines(),
                     "chosen": list(selection.free),
                     "beam_model": repr(selection.beam_model),
                     "fits": {n: {"converged": f.converged, "result": f.result,
                                  "describe": mech.describe(f.result),
                                  "fit_rms_nm": f.rms_nm, "fit_rms_urad": f.rms_urad,
                                  "gauge": len(f.gauge), "unidentifiable": list(f.unidentifiable)}
                              for n, f in fits.items()}}
            if cfg["cv"] and k == 0 and bench == cfg["benches"][0] \
                    and layout == cfg["layouts"][0]:
                cv = cal.select_model(drawing, train, (cal.COMPLIANT, cal.BENCH),
                                      beam_models=(mech.BeamModel(shear=False),),
                                      criterion="cv")
                entry["cross_validation"] = cv.summary().splitlines()
            machines.append(entry)
            selections.append(selection)
            for n in cfg["curve"]:
                fit = selection.calibration if n == cfg["train"] else cal.calibrate(
                    drawing, train.subset(slice(0, n)), selection.free,
                    beam_model=selection.beam_model)
                curve_errors.setdefault(n, []).append(tolerance.pose_errors(
                    drawing, fit.predict(held.inputs, load), held.poses))
        rows = {}
        for name, e in errors.items():
            position, rotation, axes = ms.noise_ratios(np.concatenate(e))
            rows[name] = {"position": position, "rotation": rotation, "axes": axes}
        curve = [{"n": n, **dict(zip(("position", "rotation"),
                                     ms.noise_ratios(np.concatenate(e))[:2], strict=True))}
                 for n, e in curve_errors.items()]
        reached = [c["n"] for c in curve if max(c["position"], c["rotation"]) <= GOAL]
        out[f"({layout}) {bench}"] = {"rows": rows, "curve": curve,
                                      "fewest_poses": min(reached) if reached else None,
                                      "machines": machines}
    return out


def main(argv=None):
    p = cli.parser(__doc__, "results/calibrate", "1 machine of (b), 40 poses, 40 held out, no "
                   "curve (against 2 machines of each layout, 40, 40, a curve)")
    p.add_argument("--layout", choices=("a", "b", "both"), default=None,
                   help="the paper's structure (default: both; quick: b)")
    p.add_argument("--bench", choices=("opensees", "fine", "both"), default=None,
                   help="the bench's code (default: both; quick: opensees)")
    p.add_argument("--machines", type=int, default=None,
                   help="machines per layout (default: 2; quick: 1)")
    p.add_argument("--curve", action="store_true",
                   help="the curve of held-out error against n D-optimal poses (12, 20, 30, 40) "
                        "in a quick run too")
    args = p.parse_args(argv)
    out = cli.start(args)
    cfg = dict(QUICK if args.quick else FULL)
    if args.machines:
        cfg["machines"] = args.machines
    if args.curve:
        cfg["curve"] = FULL["curve"]
    if args.layout:
        cfg["layouts"] = ("a", "b") if args.layout == "both" else (args.layout,)
    benches = (cfg["benches"] if args.bench is None else ("opensees", "fine")
               if args.bench == "both" else (args.bench,))
    cfg["benches"] = benches
    if "opensees" in benches and not fe.opensees_available():
        print("openseespy is not installed (pip install -e '.[fe]'): the fine-mesh bench only")
        benches = tuple(b for b in benches if b != "opensees") or ("fine",)
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    results = {}
    for layout in cfg["layouts"]:
        results.update(run_layout(layout, cfg, benches, rng, not args.no_progress))
    noise = (ms.DEFAULT_POSITION_STD * 1e6, ms.DEFAULT_ROTATION_STD * 1e6)
    summary = {**{k: v for k, v in cfg.items() if k not in ("select_from", "beam_models")},
               "select_from": [list(c) for c in cfg["select_from"]],
               "beam_models": [repr(m) for m in cfg["beam_models"]], "goal": GOAL,
               "noise_nm_urad": noise, "max_rotation_rad": MAX_ROTATION, "results": results,
               "seconds": time.perf_counter() - t0}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    plot(results, out / "calibration.png")
    table = []
    for key, res in results.items():
        for name, row in res["rows"].items():
            table.append((key, name, row["position"], row["rotation"],
                          " ".join(f"{a:.2f}" for a in row["axes"])))
    cli.summary_table(f"held-out RMS per axis over the noise ({noise[0]:g} nm, {noise[1]:g} urad"
                      f"), {cfg['machines']} machine(s) x {cfg['held_out']} poses, "
                      f"{cfg['train']} measured", table,
                      ("bench", "model", "position", "rotation", "x y z rx ry rz"))
    for key, res in results.items():
        print(f"{key}: chosen {res['machines'][0]['chosen']} "
              f"{res['machines'][0]['beam_model']}; fewest poses to {GOAL:g} x: "
              f"{res['fewest_poses']}")
    ok = all(max(r["rows"]["selected"]["position"], r["rows"]["selected"]["rotation"]) <= GOAL
             and max(r["rows"]["rigid"]["position"], r["rows"]["rigid"]["rotation"]) > GOAL
             for r in results.values())
    print(f"\n{'ok' if ok else 'FAILED'}: the selected calibration within {GOAL:g} x the noise "
          f"on every bench, rigid not ({summary['seconds']:.0f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
