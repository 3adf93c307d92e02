"""Dynamics: natural frequencies, mode shapes and the platform's FRF, checked in OpenSees.

Run `python -m experiments.dynamics [--quick] [--seed N] [--out results/dynamics]`.

1. At home, sliders clamped: the first twelve frequencies of (a), (b) and the optimised design
   (`optimize.study.committed_study`), unloaded with no payload, and with the paper's 27 N read as
   a payload of 2.752 kg under its weight (the paper's load). (a) and (b) are the same geometry
   there: their frequencies agree to round-off.
2. Across the workspace: the first frequency at random poses (compliant inverse under the load,
   with the payload) for (a) and (b), and the first-frequency maps of the section z = 0
   (`mechanism.analysis.maps.frequency_map`) with their difference: where the layouts differ.
3. The platform's dynamic compliance (`mechanism.compliant.modes.frequency_response`, 1 % modal
damping) at
   home, with and without the payload, as a Bode magnitude.
4. OpenSees (`mechanism.verify.fe.opensees_modes`): the same model (Euler-Bernoulli, no rotary
inertia:
   `mechanism.PLAIN_COROTATIONAL`) at home and at loaded poses; and how far our default model
   (Timoshenko with rotary inertia) is from it.
5. The mesh: the first twelve frequencies at home as the hinges and struts are meshed finer.

Writes home_frequencies.json, workspace_frequencies.json, frequency_maps.json/.png, frf.png,
mode_shapes.png, opensees.json, mesh.json and summary.json; see experiments/README.md. Exits
with status 1 where OpenSees' frequencies differ from ours by more than 1 %.
"""

import dataclasses
import json
import time

import numpy as np
from matplotlib.figure import Figure

import mechanism as mech
from mechanism import fe, modes, plot
from mechanism.core.progress import progress_bar
from optimize import objectives
from optimize.study import committed_study

from . import cli


PAYLOAD_KG = objectives.PAYLOAD_KG
"""The paper's 27 N read as a payload's mass, kg (g = 9.81 m/s^2); its weight is the load."""
OPENSEES_BAR = 0.01
FULL = {"poses": 128, "grid": 21, "opensees_poses": 4, "frf_points": 600,
        "meshes": ((2, 1), (3, 2), (4, 4), (6, 8))}
QUICK = {"poses": 16, "grid": 7, "opensees_poses": 1, "frf_points": 200,
         "meshes": ((2, 1), (4, 4))}


def _cases(load):
    """(name, load, payload) of the two loading cases."""
    return (("no payload", None, 0.0), (f"{PAYLOAD_KG:.3f} kg", load, PAYLOAD_KG))


def home_frequencies(designs, load):
    out = {}
    for name, d in designs.items():
        home = mech.rigid_ik(d, np.zeros(6))[0]
        out[name] = {}
        for case, case_load, payload in _cases(load):
            m = modes.solve_modes(d, home, case_load, payload)
            out[name][case] = {"frequencies_hz": np.asarray(m.frequencies_hz).tolist(),
                               "platform_participation":
                                   np.asarray(m.platform_participation).tolist(),
                               "converged": bool(m.converged), "result": int(m.result)}
    return out


def workspace_frequencies(designs, load, n, seed):
    """First frequencies at n random poses (the same poses for every design)."""
    poses = mech.workspace.random_poses(designs["(b)"], n, np.random.default_rng(seed))
    out = {"poses": poses.tolist()}
    for name in ("(a)", "(b)"):
        d = designs[name]
        eq = mech.solve_inverse(d, poses, load)
        m = modes.modes_at(d, eq, PAYLOAD_KG, n_modes=2)
        f = np.asarray(m.frequencies_hz)
        ok = np.asarray(m.converged)
        out[name] = {"first_hz": f[:, 0].tolist(), "second_hz": f[:, 1].tolist(),
                     "converged": ok.tolist(), "result": np.asarray(m.result).tolist()}
    fa, fb = (np.asarray(out[k]["first_hz"]) for k in ("(a)", "(b)"))
    both = np.asarray(out["(a)"]["converged"]) & np.asarray(out["(b)"]["converged"])
    out["a_over_b"] = (fa / fb).tolist()
    out["max_relative_difference"] = float(np.max(np.abs(fa[both] / fb[both] - 1)))
    return out


def frequency_maps(designs, load, grid):
    """The maps of (a) and (b) on one grid (spanning the larger section), point by point."""
    extent = max(1.05 * float(np.max(np.abs(mech.workspace.workspace_section(designs[k], "xy"))))
                 for k in ("(a)", "(b)"))
    return {name: mech.maps.frequency_map(designs[name], "xy", grid, load, PAYLOAD_KG,
                                          extent=extent) for name in ("(a)", "(b)")}


def plot_frequency_maps(maps):
    """The first-frequency maps of (a) and (b) and their difference (a - b), Hz."""
    fig = Figure(figsize=(15, 4.6))
    axes = fig.subplots(1, 3)
    top = max(np.nanmax(m.first_frequency) for m in maps.values())
    low = min(np.nanmin(m.first_frequency) for m in maps.values())
    for ax, (name, m) in zip(axes, maps.items(), strict=False):
        plot.plot_section_map(m, "first_frequency", ax=ax, title=f"{name}: first natural "
                              f"frequency (Hz)\n{np.nanmin(m.first_frequency):.1f} .. "
                              f"{np.nanmax(m.first_frequency):.1f} Hz")
        ax.collections[0].set_clim(low, top)
    a, b = maps["(a)"], maps["(b)"]
    diff = a.first_frequency - b.first_frequency
    limit = float(np.nanmax(np.abs(diff))) or 1.0
    mesh = axes[2].pcolormesh(a.axis, a.axis, diff, cmap="RdBu_r", vmin=-limit, vmax=limit,
                              shading="auto")
    fig.colorbar(mesh, ax=axes[2], label="(a) - (b) first frequency (Hz)")
    axes[2].plot(*np.asarray(a.boundary).T, color="0.4", lw=1)
    axes[2].set(aspect="equal", xlabel="x (mm)", ylabel="y (mm)",
                title=f"(a) - (b): {np.nanmin(diff):+.1f} .. {np.nanmax(diff):+.1f} Hz\n"
                      "(near 0 at home; where both reach)")
    fig.suptitle(f"First natural frequency over the section z = 0, payload {PAYLOAD_KG:.3f} kg "
                 "under the paper's 27 N, sliders clamped", fontsize=10)
    fig.tight_layout()
    return fig


def opensees_agreement(designs, load, n_poses, seed, progress=True):
    """Our frequencies against OpenSees' on the same model, at home (both cases) and at loaded
    poses with the payload; and our default model's distance from it."""
    d = designs["(a)"]
    home = np.asarray(mech.rigid_ik(d, np.zeros(6))[0])
    rng = np.random.default_rng(seed + 1)
    poses = np.zeros((n_poses, 6))
    poses[:, :3] = rng.uniform(-1.5, 1.5, (n_poses, 3))     # zero orientation: OpenSees' nodal mass
    cases = [("home, no payload", home, None, 0.0), (f"home, {PAYLOAD_KG:.3f} kg", home, load,
                                                     PAYLOAD_KG)]
    cases += [(f"pose {np.round(p[:3], 2).tolist()} mm, {PAYLOAD_KG:.3f} kg",
               np.asarray(mech.rigid_ik(d, p)[0]), load, PAYLOAD_KG) for p in poses]
    rows = []
    for name, inputs, case_load, payload in progress_bar(cases, progress, desc="OpenSees"):
        same = modes.solve_modes(d, inputs, case_load, payload, model=mech.PLAIN_COROTATIONAL)
        default = modes.solve_modes(d, inputs, case_load, payload)
        theirs = fe.opensees_modes(d, inputs, case_load, payload)
        f_same, f_default = np.asarray(same.frequencies_hz), np.asarray(default.frequencies_hz)
        rows.append({"case": name, "opensees_hz": theirs.frequencies_hz.tolist(),
                     "ours_same_model_hz": f_same.tolist(), "ours_default_hz": f_default.tolist(),
                     "max_relative_difference": float(np.max(np.abs(
                         f_same / theirs.frequencies_hz - 1))),
                     "default_model_difference": float(np.max(np.abs(
                         f_default / theirs.frequencies_hz - 1))),
                     "converged": bool(theirs.converged and same.converged),
                     "opensees_seconds": theirs.seconds})
    return rows


def mesh_study(design, meshes, load):
    rows = []
    for nh, ns in meshes:
        d = dataclasses.replace(design, elements_per_hinge=nh, elements_per_strut=ns)
        home = mech.rigid_ik(d, np.zeros(6))[0]
        f = {case: np.asarray(modes.solve_modes(d, home, case_load, payload).frequencies_hz)
             for case, case_load, payload in _cases(load)}
        rows.append({"elements_per_hinge": nh, "elements_per_strut": ns,
                     **{case: v.tolist() for case, v in f.items()}})
    finest = rows[-1]
    for r in rows:
        r["change_to_finest"] = {case: float(np.max(np.abs(np.asarray(r[case])
                                                            / np.asarray(finest[case]) - 1)))
                                 for case, _, _ in _cases(load)}
    return rows


def main(argv=None):
    parser = cli.parser(__doc__, "results/dynamics",
                        "fewer workspace poses, a coarser map, one OpenSees pose, two meshes")
    args = parser.parse_args(argv)
    out = cli.start(args)
    plan = QUICK if args.quick else FULL
    t0 = time.perf_counter()
    load = np.asarray(mech.reference.paper_load())
    designs = {"(a)": mech.paper_design("a"), "(b)": mech.paper_design("b"),
               "optimised": committed_study().design}

    home = home_frequencies(designs, load)
    (out / "home_frequencies.json").write_text(json.dumps(home, indent=1))
    cases = [case for case, _, _ in _cases(load)]
    a_b = max(float(np.max(np.abs(np.asarray(home["(a)"][c]["frequencies_hz"])
                                  / np.asarray(home["(b)"][c]["frequencies_hz"]) - 1)))
              for c in cases)
    optimised_vs_b = {c: home["optimised"][c]["frequencies_hz"][0]
                      / home["(b)"][c]["frequencies_hz"][0] - 1 for c in cases}

    work = workspace_frequencies(designs, load, plan["poses"], args.seed)
    (out / "workspace_frequencies.json").write_text(json.dumps(work))
    maps = frequency_maps(designs, load, plan["grid"])
    (out / "frequency_maps.json").write_text(json.dumps({k: m.to_dict() for k, m in maps.items()}))
    plot_frequency_maps(maps).savefig(out / "frequency_maps.png", dpi=120)

    d = designs["(a)"]
    s_home = mech.rigid_ik(d, np.zeros(6))[0]
    freqs = np.geomspace(10.0, 5000.0, plan["frf_points"])
    responses, home_modes = {}, {}
    for case, case_load, payload in _cases(load):
        home_modes[case] = modes.solve_modes(d, s_home, case_load, payload)
        responses[case] = np.asarray(modes.frequency_response(home_modes[case], freqs))
    plot.plot_frequency_response(freqs, responses, title="(a) (= (b)) at home: the platform's "
                                 "dynamic compliance, 1 % modal damping, sliders clamped"
                                 ).savefig(out / "frf.png", dpi=120)
    plot.plot_mode_shapes(d, home_modes[cases[1]], title=f"(a) at home with {PAYLOAD_KG:.3f} kg "
                          "under its weight: the first six modes").savefig(out / "mode_shapes.png",
                                                                            dpi=110)
    plot.plot_mode_shapes(d, home_modes[cases[0]], title="(a) at home, no payload: the first "
                          "six modes").savefig(out / "mode_shapes_no_payload.png", dpi=110)

    agreement = None
    if fe.opensees_available():
        agreement = opensees_agreement(designs, load, plan["opensees_poses"], args.seed,
                                       not args.no_progress)
        (out / "opensees.json").write_text(json.dumps(agreement, indent=1))
    mesh = mesh_study(d, plan["meshes"], load)
    (out / "mesh.json").write_text(json.dumps(mesh, indent=1))

    def first(name, case):
        return home[name][case]["frequencies_hz"][0]

    fa = np.asarray(work["(a)"]["first_hz"])
    fb = np.asarray(work["(b)"]["first_hz"])
    summary = {
        "home_first_hz": {name: {c: first(name, c) for c in cases} for name in designs},
        "home_a_vs_b_max_relative_difference": a_b,
        "optimised_first_vs_b": optimised_vs_b,
        "workspace_first_hz": {"(a)": [float(fa.min()), float(np.median(fa)), float(fa.max())],
                               "(b)": [float(fb.min()), float(np.median(fb)), float(fb.max())]},
        "workspace_a_vs_b_max_relative_difference": work["max_relative_difference"],
        "map_first_hz": {k: [float(np.nanmin(m.first_frequency)),
                             float(np.nanmax(m.first_frequency))] for k, m in maps.items()},
        "opensees_worst": None if agreement is None else max(
            r["max_relative_difference"] for r in agreement),
        "opensees_default_model_worst": None if agreement is None else max(
            r["default_model_difference"] for r in agreement),
        "mesh_change_to_finest": mesh[0]["change_to_finest"],
        "wall_s": time.perf_counter() - t0,
    }
    (out / "summary.json").write_text(json.dumps(summary, indent=1))
    table = [(f"{name} at home, first frequency ({c})", f"{first(name, c):.1f} Hz")
             for name in designs for c in cases]
    table += [("(a) against (b) at home (same geometry)", f"{a_b:.1e} relative"),
              *[(f"optimised against (b) at home ({c})", f"{100 * v:+.1f} %")
                for c, v in optimised_vs_b.items()],
              *[(f"{k} over {plan['poses']} workspace poses (min, median, max)",
                 " / ".join(f"{v:.1f}" for v in summary["workspace_first_hz"][k]) + " Hz")
                for k in ("(a)", "(b)")],
              ("(a) against (b) across the workspace", f"{100 * work['max_relative_difference']:.1f} % at most")]
    if agreement is not None:
        table += [("OpenSees, same model: worst of the first twelve",
                   f"{100 * summary['opensees_worst']:.4f} % ({len(agreement)} cases)"),
                  ("OpenSees against our default model (Timoshenko, rotary inertia)",
                   f"{100 * summary['opensees_default_model_worst']:.2f} %")]
    table += [(f"mesh {plan['meshes'][0]} against {plan['meshes'][-1]} ({c})",
               f"{100 * v:.2f} %") for c, v in summary["mesh_change_to_finest"].items()]
    table.append(("wall time", f"{summary['wall_s']:.0f} s"))
    cli.summary_table("Summary: dynamics", table)
    print(f"wrote {out}/")
    failed = agreement is not None and summary["opensees_worst"] > OPENSEES_BAR
    return 1 if failed else 0


if __name__ == "__main__":
    raise SystemExit(main())
