"""Implicit derivatives against central finite differences on random designs.

Run `python -m experiments.check_gradients [--cases 10] [--quick] [--seed N]
[--out results/gradients]`.
For each random (design, pose, load) case it checks, per parameter group (every float leaf of the
design, the pose, the inputs, the load), the derivatives of the forward-solve pose, the inverse
solve's corrected inputs, the peak hinge stress, the platform stiffness and the rigid workspace
volume with `mechanism.core.gradcheck` (2nd/4th-order central differences, steps 1e-2 .. 1e-6
relative), and writes `report.json` with the worst relative error per quantity and group.
"""

import dataclasses
import json
import pathlib
import sys
import time

import jax.numpy as jnp
import numpy as np

import mechanism as mech
from mechanism import gradcheck
from mechanism.core.progress import progress_bar
from mechanism.core.units import DEG

from . import cli


TOL = mech.SolverConfig(tol=1e-8)   # tighter than the default 1e-7 N: less FD noise
LOAD = mech.reference.paper_load()   # N, N*mm
BAR = 1e-6                           # the bar on the relative error
FLOOR = 1e-4                         # errors relative to >= 1e-4 of the output's largest derivative
QUANTITIES = ("forward_pose", "corrected", "peak_hinge_stress", "stiffness")


def random_design(rng, layout):
    """The paper's structure with every float parameter perturbed (radii and lengths by up to
    +-5 %, angles by up to 2 deg, Young's moduli by up to 10 %)."""
    d = mech.paper_design(layout)
    deg = np.pi / 180
    scale = lambda x, f=0.05: float(x) * (1 + rng.uniform(-f, f))  # noqa: E731
    return dataclasses.replace(
        d, platform_radius=scale(d.platform_radius), base_radius=scale(d.base_radius),
        alpha=float(d.alpha) + rng.uniform(-2, 2) * deg,
        platform_offsets=np.asarray(d.platform_offsets) + rng.uniform(-1, 1, 6) * deg,
        slider_angles=np.asarray(d.slider_angles) + rng.uniform(-2, 2, 6) * deg,
        slider_tilts=rng.uniform(-2, 2, 6) * deg,
        hinge_radius=scale(d.hinge_radius), hinge_length=scale(d.hinge_length),
        strut_radius=scale(d.strut_radius), strut_length=scale(d.strut_length, 0.02),
        hinge_material=mech.Material(scale(d.hinge_material.youngs_modulus, 0.1), 0.3,
                                     d.hinge_material.yield_strength,
                                     scale(d.hinge_material.density)),
        strut_material=mech.Material(scale(d.strut_material.youngs_modulus, 0.1), 0.33,
                                     d.strut_material.yield_strength,
                                     scale(d.strut_material.density)))


def cases(n, seed=0):
    """n random (design, pose, load) cases, alternating structures (a) and (b); loads 27 N down
    plus up to 3 N and 30 N mm in every component."""
    rng = np.random.default_rng(seed)
    out = []
    for i in range(n):
        design = random_design(rng, "ab"[i % 2])
        pose = mech.workspace.random_poses(design, 1, rng, 1.5, 1.0 * DEG, batch=1)[0]
        load = LOAD + np.concatenate([rng.uniform(-3, 3, 3), rng.uniform(-30, 30, 3)])
        out.append((design, pose, load))
    return out


def mechanism_quantities(params):
    """The compliant quantities at one (design, pose, inputs, load) point."""
    design, pose, inputs, load = params
    inverse = mech.solve_inverse(design, pose, load=load, config=TOL)
    forward = mech.solve_forward(design, inputs, load=load, config=TOL)
    return {"forward_pose": forward.pose,
            "corrected": inverse.corrected,
            "peak_hinge_stress": jnp.max(inverse.hinge_stress),
            "stiffness": mech.stiffness_at(design, forward)}


def workspace_volume(design):
    """Rigid ray-cast workspace volume (mm^3), zero orientation, a coarse 6 x 12 ray grid."""
    return mech.workspace.workspace(design, n_theta=6, n_phi=12).volume


def check_mechanism(case, mode="forward"):
    design, pose, load = case
    inputs = np.asarray(mech.solve_inverse(design, pose, load=load, config=TOL).inputs)
    return gradcheck.check_gradients(mechanism_quantities, (design, pose, inputs, load),
                                     mode=mode, floor=FLOOR)


def check_workspace(design):
    return gradcheck.check_gradients(workspace_volume, design, floor=FLOOR)


def main(argv=None):
    parser = cli.parser(__doc__, "results/gradients", "one case")
    parser.add_argument("--cases", type=int, default=10, help="random cases")
    args = parser.parse_args(argv)
    mech.enable_compilation_cache()   # on by default in experiments (HEXAFLEX_CACHE_DIR)
    n = 1 if args.quick else args.cases
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    worst = {}
    t0 = time.perf_counter()
    for i, case in enumerate(progress_bar(cases(n, args.seed), not args.no_progress,
                                          total=n, desc="gradient cases")):
        reports = {"mechanism": check_mechanism(case), "workspace": check_workspace(case[0])}
        for report in reports.values():
            for key, check in report.items():
                quantity, _, group = key.rpartition(":")
                entry = worst.setdefault(quantity or "workspace_volume", {}).setdefault(group, check)
                if check.error >= entry.error:
                    worst[quantity or "workspace_volume"][group] = check
        print(f"case {i + 1}/{n} ({time.perf_counter() - t0:.0f} s): worst "
              + ", ".join(f"{q} {max(c.error for c in g.values()):.1e}" for q, g in worst.items()))
    summary = {q: {g: c._asdict() for g, c in groups.items()} for q, groups in worst.items()}
    result = {"cases": n, "bar": BAR, "floor": FLOOR, "tol_N": TOL.tol, "worst": summary,
              "passed": all(c.error <= BAR for g in worst.values() for c in g.values())}
    (out / "report.json").write_text(json.dumps(result, indent=1))
    for q, groups in worst.items():
        name, check = max(groups.items(), key=lambda kv: kv[1].error)
        print(f"{q:18s} worst {check.error:.1e} ({name}, step {check.step:g}, order "
              f"{check.order})")
    print(f"wrote {out / 'report.json'}; all within {BAR:g}: {result['passed']}")
    cli.summary_table(f"Summary: implicit derivatives against central differences ({n} cases)",
                      [(q, max(c.error for c in g.values()),
                        max(g.items(), key=lambda kv: kv[1].error)[0]) for q, g in worst.items()]
                      + [("all within", BAR, "passed" if result["passed"] else "FAILED")],
                      header=("quantity", "worst relative error", "group"))
    return result


if __name__ == "__main__":
    sys.exit(0 if main()["passed"] else 1)
