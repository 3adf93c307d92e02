"""Calibrating built machines: the model fitted to measured poses, rigid against compliant.

Run `python -m experiments.calibrate [--quick] [--seed N] [--layout a|b] [--out results/calibrate]`.

For each of 20 machines (quick: 3) of the paper's structure (a) (`--layout`):
1. Its deviations drawn from the tolerance table (`tolerance.draw`, `tolerance.built_machine`:
   base and platform points, hinge and strut lengths, slider directions, hinge radius, moduli),
   and its sliders' zero offsets uniform in +-0.01 mm.
2. The bench: the machine modelled finer than the model calibrated (8 elements per hinge
   against the default 2, so the fit meets a model-form difference, as on a real bench); at each
   pose the inputs commanded are the drawing's compliant inverse under the paper's 27 N, the
   measured pose the machine's forward solve there plus noise (20 nm per axis, 0.1 urad per axis:
   `measurements.DEFAULT_POSITION_STD`, `DEFAULT_ROTATION_STD`).
3. Calibrations from the drawing (`mechanism.calibrate`): rigid (`calibration.GEOMETRIC`, 54
   parameters: a kinematic calibration) and compliant (`calibration.COMPLIANT`, 55: the geometry
   and the hinge radius) on n D-optimal poses (`mechanism.calibration_poses`, picked once on the
   drawing), and compliant on n random poses.
4. Held-out poses (m random): each model's prediction at the commanded inputs against the
   measured pose; RMS per axis (nm, urad) over the held-out poses of every machine.

Writes summary.json and calibration.png; see experiments/README.md. Exits with status 1 where
the compliant calibration's held-out RMS is above 2 x the noise (per axis), or the rigid one's
is not.
"""

import json
import time

import numpy as np
from matplotlib.figure import Figure

import mechanism as mech
from mechanism import calibration as cal, measurements as ms, tolerance
from mechanism.progress import progress_bar

from . import cli


FULL = {"machines": 20, "poses": 30, "held_out": 100}
QUICK = {"machines": 3, "poses": 24, "held_out": 30}
FINE_ELEMENTS = 8
GOAL = 2.0                      # held-out RMS per axis over the noise
OFFSET = 0.01                   # mm, the sliders' zero offsets (+-)
REGION = {"max_translation": 1.5, "max_rotation": 0.01}   # mm, rad about home
CANDIDATES = 300


def measure(machine, inputs, load, rng):
    """The bench: the machine's forward poses at `inputs` plus the default noise."""
    eq = mech.solve_forward(machine, inputs, load, config=cal.COMPLIANT_CONFIG)
    if not np.all(np.asarray(eq.converged)):
        raise RuntimeError("the bench model's forward solve did not converge")
    pose = np.asarray(eq.pose)
    noise = np.concatenate([rng.normal(0.0, ms.DEFAULT_POSITION_STD, (len(pose), 3)),
                            rng.normal(0.0, ms.DEFAULT_ROTATION_STD, (len(pose), 3))], axis=1)
    return ms.measurements(inputs, pose + noise, load)


def prediction_errors(design, data, model):
    """Model minus measurement at the samples' inputs, [position mm, rotation vector rad]."""
    if model == "rigid":
        pose = mech.rigid_fk(design, data.inputs, config=cal.RIGID_CONFIG).pose
    else:
        pose = mech.solve_forward(design, data.inputs, data.load,
                                  config=cal.COMPLIANT_CONFIG).pose
    return np.stack([np.asarray(tolerance.pose_error(design, p, t))
                     for p, t in zip(np.asarray(pose), data.poses, strict=True)])


def per_axis_rms(errors):
    """(position nm, rotation urad): the RMS over samples and axes."""
    e = np.concatenate(errors)
    return (float(np.sqrt(np.mean(e[:, :3] ** 2)) * 1e6),
            float(np.sqrt(np.mean(e[:, 3:] ** 2)) * 1e6))


def plot(rows, path):
    fig = Figure(figsize=(8.5, 3.6), layout="constrained")
    names = list(rows)
    for k, (unit, noise) in enumerate((("nm", ms.DEFAULT_POSITION_STD * 1e6),
                                       ("urad", ms.DEFAULT_ROTATION_STD * 1e6))):
        ax = fig.add_subplot(1, 2, k + 1)
        values = [rows[n][k] for n in names]
        ax.bar(range(len(names)), values, color=["0.6", "C1", "C0", "C2"][:len(names)])
        ax.axhline(noise, color="k", lw=0.8, label="noise")
        ax.axhline(GOAL * noise, color="k", ls="--", lw=0.8, label=f"{GOAL:g} x noise")
        ax.set_yscale("log")
        ax.set_xticks(range(len(names)), names, rotation=20, fontsize=8)
        ax.set_ylabel(f"held-out RMS per axis, {unit}")
        ax.legend(fontsize=8)
    fig.suptitle("prediction of held-out poses before and after calibration")
    fig.savefig(path, dpi=120)


def main(argv=None):
    p = cli.parser(__doc__, "results/calibrate", "3 machines, 24 poses, 30 held out (against "
                   "20, 30, 100)")
    p.add_argument("--layout", choices=("a", "b"), default="a", help="the paper's structure")
    args = p.parse_args(argv)
    out = cli.start(args)
    cfg = QUICK if args.quick else FULL
    drawing = mech.paper_design(args.layout)
    fine = mech.paper_design(args.layout, elements_per_hinge=FINE_ELEMENTS)
    load = mech.reference.paper_load()
    rng = np.random.default_rng(args.seed)
    t0 = time.perf_counter()
    candidates = mech.workspace.random_poses(drawing, CANDIDATES, rng, **REGION)
    chosen = cal.calibration_poses(drawing, cfg["poses"], candidates=candidates, load=load)
    random_pick = rng.choice(CANDIDATES, cfg["poses"], replace=False)
    held_poses = mech.workspace.random_poses(drawing, cfg["held_out"], rng, **REGION)
    commanded = {"chosen": chosen.inputs, "random": np.asarray(mech.solve_inverse(
        drawing, candidates[random_pick], load).inputs),
        "held": np.asarray(mech.solve_inverse(drawing, held_poses, load).inputs)}
    deviations = tolerance.draw(cfg["machines"], seed=args.seed)
    errors = {k: [] for k in ("drawing", "rigid", "compliant", "compliant, random poses")}
    machines, seconds = [], {"rigid": 0.0, "compliant": 0.0}
    for k in progress_bar(range(cfg["machines"]), not args.no_progress, desc="machines"):
        machine = tolerance.built_machine(fine, deviations[k], rng.uniform(-OFFSET, OFFSET, 6))
        data = {name: measure(machine, q, load, rng) for name, q in commanded.items()}
        fits = {}
        for label, model, poses in (("rigid", "rigid", "chosen"),
                                    ("compliant", "compliant", "chosen"),
                                    ("compliant, random poses", "compliant", "random")):
            t = time.perf_counter()
            fits[label] = cal.calibrate(drawing, data[poses], model=model)
            seconds[model] += time.perf_counter() - t
            errors[label].append(prediction_errors(fits[label].design, data["held"], model))
        errors["drawing"].append(prediction_errors(drawing, data["held"], "compliant"))
        machines.append({label: {"converged": f.converged, "result": f.result,
                                 "iterations": f.iterations, "fit_rms_nm": f.rms_nm,
                                 "fit_rms_urad": f.rms_urad,
                                 "min_singular_value": float(f.singular_values[-1]),
                                 "unidentifiable": list(f.unidentifiable)}
                         for label, f in fits.items()})
    rows = {name: per_axis_rms(e) for name, e in errors.items()}
    noise = (ms.DEFAULT_POSITION_STD * 1e6, ms.DEFAULT_ROTATION_STD * 1e6)
    summary = {"layout": args.layout, **cfg, "fine_elements_per_hinge": FINE_ELEMENTS,
               "region": REGION, "noise_nm_urad": noise,
               "held_out_rms_per_axis": {n: {"nm": r[0], "urad": r[1]} for n, r in rows.items()},
               "selection": {"log_det": chosen.log_det,
                             "min_singular_value": chosen.min_singular_value},
               "calibration_seconds_mean": {m: s / cfg["machines"] for m, s in seconds.items()},
               "machines": machines, "seconds": time.perf_counter() - t0}
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    plot(rows, out / "calibration.png")
    cli.summary_table(
        f"held-out poses, {cfg['machines']} machines of ({args.layout}) x {cfg['held_out']} poses,"
        f" {cfg['poses']} measured (noise {noise[0]:g} nm, {noise[1]:g} urad per axis)",
        [(n, r[0], r[0] / noise[0], r[1], r[1] / noise[1]) for n, r in rows.items()],
        ("model", "RMS nm", "/ noise", "RMS urad", "/ noise"))
    compliant, rigid = rows["compliant"], rows["rigid"]
    ok = (compliant[0] <= GOAL * noise[0] and compliant[1] <= GOAL * noise[1]
          and (rigid[0] > GOAL * noise[0] or rigid[1] > GOAL * noise[1]))
    print(f"\n{'ok' if ok else 'FAILED'}: compliant calibration within {GOAL:g} x the noise, "
          f"rigid not ({summary['seconds']:.0f} s)")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
