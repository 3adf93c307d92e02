"""The mechanism in CalculiX (`ccx`, Debian calculix-ccx): B32R beams of circular section,
`*STATIC` with NLGEOM, the input deck, the run, and the one reader of its .dat output
(`read_dat_blocks`, also the solid study's). CalculiX expands every beam into 20-node bricks,
which is not beam theory: `calculix_hinge_gap` measures the gap on a single hinge.
"""

import os
import shutil
import subprocess
import tempfile
import time

import numpy as np

from ..design import N_LIMBS, Design
from .fe_model import (
    SPOKE_STIFFNESS,
    FEGeometry,
    FESolution,
    fe_geometry,
    fe_materials,
    fit_pose,
    slider_moves,
)


STUB_LENGTH = 0.1  # CalculiX knot stubs at the sliders, in hinge radii


CALCULIX_TIMEOUT_S = 600  # a ccx run longer than this counts as failed


def calculix_available() -> bool:
    """True where the CalculiX solver `ccx` is on the PATH."""
    return shutil.which("ccx") is not None


def calculix_deck(design: Design, inputs, load=None, name: str = "hexaflex",
                  geo: FEGeometry = None, extensions=None) -> str:
    """A CalculiX input deck: the mechanism with B32R beams (3 nodes per element, circular
    sections), slider motions imposed, the wrench [N, N mm] on the centre node 1, NLGEOM.

    Strut PZT extensions (6,) mm, where given, are thermal expansions: strut i's material
    STRUT<i+1> expands by e_i / l_s per kelvin and every node warms by 1 K in the step (the
    hinges and spokes do not expand). An isotropic expansion also widens the strut's section by
    the same strain (2e-4 at 16 um), which the beam model's imposed stretch does not.

    Node numbers: centre 1; limb i (0-based) has nodes 1000 (i + 1) + k, k = 0 .. 2 n_e (slider
    end first, platform end last); spoke midpoints 10 + i; the knot stub at slider i (an unloaded
    cross beam 0.1 hinge radii long) 20 + 2 i and 21 + 2 i. The .dat file prints the displacements
    of set PLATFORM (centre and platform ends), translations only: the platform rotation is the
    one that takes the home platform ends (relative to the centre) onto the displaced ones, as
    `calculix_forward` fits it (Kabsch).
    """
    if design.as_built and (np.any(np.asarray(design.hinge_radius_errors) != 0)
                            or np.any(np.asarray(design.strut_stiffness_errors) != 0)):
        raise ValueError("calculix_deck draws the drawn hinge and strut sections: a design with "
                         "hinge_radius_errors or strut_stiffness_errors needs opensees_script")
    load = np.zeros(6) if load is None else np.asarray(load, float)
    geo = fe_geometry(design) if geo is None else geo
    hinge, strut = fe_materials(design)
    n_e = geo.fractions.shape[1] - 1
    nodes, elements, ends, sliders = [(1, geo.centre)], [], [], []
    for i in range(N_LIMBS):
        base = 1000 * (i + 1)
        fine = np.interp(np.arange(2 * n_e + 1) / 2.0, np.arange(n_e + 1), geo.fractions[i])
        for k, f in enumerate(fine):
            nodes.append((base + k, geo.starts[i] + f * (geo.ends[i] - geo.starts[i])))
        sliders.append(base)
        ends.append(base + 2 * n_e)
        for e in range(n_e):
            kind = "H" if geo.hinge[e] else "S"
            elements.append((f"{kind}{i + 1}", base * 10 + e + 1,
                             (base + 2 * e, base + 2 * e + 1, base + 2 * e + 2)))
        nodes.append((10 + i, 0.5 * (geo.centre + geo.ends[i])))
        elements.append((f"P{i + 1}", 100 + i, (1, 10 + i, ends[-1])))
        # A short unloaded stub across the slider end makes it a rigid "knot": a lone beam end's
        # rotations are held by mean-rotation constraints, which under NLGEOM let the platform of
        # a pure-z pose drift sideways by 8.5e-4 mm (measured; the structure's symmetry forbids it).
        stub = STUB_LENGTH * float(design.hinge_radius) * geo.axes[i][:, 2]
        nodes += [(20 + 2 * i, geo.starts[i] + 0.5 * stub), (21 + 2 * i, geo.starts[i] + stub)]
        elements.append((f"K{i + 1}", 200 + i, (base, 20 + 2 * i, 21 + 2 * i)))

    def fmt(v):
        return ", ".join(f"{float(x):.12g}" for x in v)

    out = [f"** {name}: hexaflex mechanism (written by mechanism.verify.fe.calculix_deck)",
           "** units mm, N, MPa; centre node 1; limb i nodes 1000(i+1) + k from the slider",
           "*NODE, NSET=NALL"]
    out += [f"{n}, {fmt(x)}" for n, x in nodes]
    for elset in sorted({e[0] for e in elements}):
        out.append(f"*ELEMENT, TYPE=B32R, ELSET={elset}")
        out += [f"{tag}, {c[0]}, {c[1]}, {c[2]}" for s, tag, c in elements if s == elset]
    out += ["*NSET, NSET=PLATFORM", ", ".join(map(str, [1] + ends))]
    spoke_e = SPOKE_STIFFNESS["calculix"] * strut[0]
    strain = (np.zeros(N_LIMBS) if extensions is None
              else np.asarray(extensions, float) / (float(design.strut_length) + (
                  np.asarray(design.limb_length_errors) if design.as_built else 0.0)))
    materials = [("HINGE", hinge), ("SPOKE", (spoke_e, 0, 0.3))]
    materials += [(f"STRUT{i + 1}", strut) for i in range(N_LIMBS)]
    for mat, (e_mod, _, nu) in materials:
        out += [f"*MATERIAL, NAME={mat}", "*ELASTIC", f"{e_mod:.12g}, {nu:.12g}"]
        if mat.startswith("STRUT") and np.any(strain != 0.0):
            out += ["*EXPANSION", f"{strain[int(mat[5:]) - 1]:.12g}"]
    d_h, d_s = 2 * float(design.hinge_radius), 2 * float(design.strut_radius)
    for i in range(N_LIMBS):
        normal = fmt(geo.axes[i][:, 1])
        radial = geo.ends[i] - geo.centre
        spoke_normal = fmt(np.cross(radial / np.linalg.norm(radial), [0.0, 0.0, 1.0]))
        # SECTION=CIRC takes the diameter, twice.
        for elset, mat, d, n in ((f"H{i + 1}", "HINGE", d_h, normal),
                                 (f"S{i + 1}", f"STRUT{i + 1}", d_s, normal),
                                 (f"P{i + 1}", "SPOKE", d_s, spoke_normal),
                                 (f"K{i + 1}", "HINGE", d_h, fmt(geo.axes[i][:, 0]))):
            out += [f"*BEAM SECTION, ELSET={elset}, MATERIAL={mat}, SECTION=CIRC",
                    f"{d:.12g}, {d:.12g}", n]
    # One increment, cut back by ccx where it fails, with its default residual controls (tighter
    # ones fail on round-off) but up to 20 iterations before it judges convergence (default 4:
    # the 2 mm z poses then failed; increments from 0.25 changed the pose by 3e-6 mm, 4x slower).
    if np.any(strain != 0.0):
        out += ["*INITIAL CONDITIONS, TYPE=TEMPERATURE", "NALL, 0.0"]
    out += ["*STEP, NLGEOM, INC=200", "*CONTROLS, PARAMETERS=TIME INCREMENTATION", "20, 40",
            "*STATIC", "1.0, 1.0, 1e-5, 1.0", "*BOUNDARY"]
    for node, move in zip(sliders, slider_moves(geo, inputs), strict=True):
        out += [f"{node}, {dof + 1}, {dof + 1}, {move[dof]:.12g}" for dof in range(3)]
        out.append(f"{node}, 4, 6, 0.0")
    if np.any(load != 0.0):
        out.append("*CLOAD")
        out += [f"1, {dof + 1}, {load[dof]:.12g}" for dof in range(6) if load[dof] != 0.0]
    if np.any(strain != 0.0):
        out += ["*TEMPERATURE", "NALL, 1.0"]
    out += ["*NODE PRINT, NSET=PLATFORM", "U", "*END STEP"]
    return "\n".join(out) + "\n"


def read_dat_blocks(dat: str, header: str) -> list:
    """Every block titled `header` (" displacements (vx,vy,vz)", " forces (fx,fy,fz)") of a
    CalculiX .dat file, in order: [{node: (3,) values}] (mm, N)."""
    out = []
    for block in dat.split(header)[1:]:
        values = {}
        for line in block.splitlines()[1:]:
            parts = line.split()
            if not parts:
                if values:
                    break
                continue
            try:
                values[int(parts[0])] = np.array([float(v) for v in parts[1:4]])
            except ValueError:
                break
        out.append(values)
    return out


def calculix_forward(design: Design, inputs, load=None, workdir=None,
                     geo: FEGeometry = None, extensions=None) -> FESolution:
    """Platform pose for slider inputs (6,) mm and strut extensions (6,) mm (default none; see
    `calculix_deck`) under `load` [N, N mm], in CalculiX.

    Writes `hexaflex.inp` to `workdir` (default a temporary folder, removed after), runs `ccx`
    and reads the platform nodes back. Not converged where ccx reports an error.
    """
    geo = fe_geometry(design) if geo is None else geo
    ok, dat, seconds = run_ccx(calculix_deck(design, inputs, load, geo=geo,
                                              extensions=extensions), workdir)
    blocks = read_dat_blocks(dat, " displacements (vx,vy,vz)")
    u = blocks[-1] if blocks else {}
    n_e = geo.fractions.shape[1] - 1
    end_nodes = [1000 * (i + 1) + 2 * n_e for i in range(N_LIMBS)]
    if not (ok and all(n in u for n in [1] + end_nodes)):
        nan = np.full(6, np.nan)
        return FESolution(nan, np.asarray(inputs, float), False, 1, float("inf"), seconds)
    centre = geo.centre + u[1]
    moved = geo.ends + np.stack([u[n] for n in end_nodes])
    return FESolution(fit_pose(geo, centre, moved), np.asarray(inputs, float), True, 1,
                      float("nan"), seconds)


def run_ccx(deck: str, workdir=None):
    """Runs a deck as `hexaflex.inp` in `workdir` (default a temporary folder, removed after):
    (ok, .dat text, seconds). Not ok where ccx fails or reports an error."""
    folder = tempfile.mkdtemp(prefix="hexaflex_ccx_") if workdir is None else str(workdir)
    os.makedirs(folder, exist_ok=True)
    try:
        with open(os.path.join(folder, "hexaflex.inp"), "w") as f:
            f.write(deck)
        t0 = time.perf_counter()
        try:
            run = subprocess.run(["ccx", "-i", "hexaflex"], cwd=folder, capture_output=True,
                                 text=True, env={**os.environ, "OMP_NUM_THREADS": "1"},
                                 timeout=CALCULIX_TIMEOUT_S)
            ok = run.returncode == 0 and "ERROR" not in run.stdout
        except subprocess.TimeoutExpired:
            ok = False
        seconds = time.perf_counter() - t0
        dat_path = os.path.join(folder, "hexaflex.dat")
        dat = open(dat_path).read() if os.path.exists(dat_path) else ""
    finally:
        if workdir is None:
            shutil.rmtree(folder, ignore_errors=True)
    return ok, dat, seconds


def calculix_hinge_gap(design: Design) -> dict:
    """How far CalculiX's expanded B32R beams are from beam theory, on one hinge of `design`.

    A cantilever of the hinge's radius, length, material and mesh (`elements_per_hinge`), clamped
    at one end, loaded at the other through a short cross stub (which makes the tip a rigid
    "knot"; a lone beam end takes point loads on its expanded section). Linear analysis. Returns
    the stiffness ratios CalculiX / beam theory for the tip's axial pull (EA / L), transverse
    load (Timoshenko: 1 / (L^3 / 3EI + L / kappa G A), Cowper's kappa) and twist (GJ / L).
    """
    n = design.elements_per_hinge
    r, length = float(design.hinge_radius), float(design.hinge_length)
    e_mod, g_mod, nu = fe_materials(design)[0]
    stub = 0.1 * r
    nodes = [(k + 1, (length * k / (2 * n), 0.0, 0.0)) for k in range(2 * n + 1)]
    tip = 2 * n + 1
    nodes += [(900, (length, 0.0, 0.5 * stub)), (901, (length, 0.0, stub))]
    base = ["*NODE, NSET=NALL"] + [f"{k}, {x:.12g}, {y:.12g}, {z:.12g}" for k, (x, y, z) in nodes]
    base += ["*ELEMENT, TYPE=B32R, ELSET=HINGE"]
    base += [f"{e + 1}, {2 * e + 1}, {2 * e + 2}, {2 * e + 3}" for e in range(n)]
    base += ["*ELEMENT, TYPE=B32R, ELSET=STUB", f"{n + 1}, {tip}, 900, 901",
             "*MATERIAL, NAME=M", "*ELASTIC", f"{e_mod:.12g}, {nu:.12g}"]
    for elset, normal in (("HINGE", "0., 1., 0."), ("STUB", "1., 0., 0.")):
        base += [f"*BEAM SECTION, ELSET={elset}, MATERIAL=M, SECTION=CIRC",
                 f"{2 * r:.12g}, {2 * r:.12g}", normal]
    base += ["*BOUNDARY", "1, 1, 6", "*STEP", "*STATIC"]
    area, inertia = np.pi * r**2, np.pi * r**4 / 4
    kappa = 6 * (1 + nu) / (7 + 6 * nu)
    theory = {"axial": e_mod * area / length,
              "bending": 1 / (length**3 / (3 * e_mod * inertia) + length / (kappa * g_mod * area)),
              "torsion": g_mod * 2 * inertia / length}
    ratios = {}
    for case, dof in (("axial", 1), ("bending", 2), ("torsion", 4)):
        size = 1e-2 if dof < 4 else 1e-2 * r
        deck = base + ["*CLOAD", f"{tip}, {dof}, {size:.12g}", "*NODE PRINT, NSET=NALL", "U",
                       "*END STEP"]
        ok, dat, _ = run_ccx("\n".join(deck) + "\n")
        blocks = read_dat_blocks(dat, " displacements (vx,vy,vz)")
        u = blocks[-1] if blocks else {}
        if not ok or tip not in u:
            raise RuntimeError(f"CalculiX failed on the hinge cantilever ({case})")
        if case == "torsion":
            response = -(u[901][1] - u[tip][1]) / stub  # twist about x from the stub's swing
        else:
            response = u[tip][dof - 1]
        ratios[case] = float(size / response / theory[case])
    return ratios
