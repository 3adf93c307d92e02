"""The mechanism in independent finite-element codes, OpenSees and CalculiX: export, solve, read.

Both models mesh each limb as `limb.limb_mesh` does (straight at home, `Design` mesh sizes), clamp
it to its slider and join its platform end to a centre node by a stiff spoke (the rigid platform:
exact for finite rotations, unlike OpenSees' rigidLink); the sliders are imposed displacements
along a_i, the platform wrench a load on the centre node, and the analysis is static with
geometric nonlinearity. The pose is read back from node positions: the centre node's and a
rotation fitted to the six platform ends (Kabsch), never from accumulated rotation dofs.

- OpenSees (`openseespy`; Debian libblas3 and liblapack3): elasticBeamColumn elements with
  Corotational transformations, Euler-Bernoulli and with a linear local strain (compare with our
  `model=beam.PLAIN_COROTATIONAL`). `opensees_script` writes the model as a runnable Python script.
  `opensees_modes`: the eigenvalue (modal) analysis of that model's tangent at its static
  equilibrium, with the limbs' consistent masses and the platform as a rigid disc.
- CalculiX (`ccx`, Debian calculix-ccx): B32R beams of circular section, `*STATIC` with NLGEOM.
  CalculiX expands every beam into 20-node bricks (one quadratic face per circular section), which
  is not beam theory: `experiments.verify_fe` measures the gap on a single hinge. `calculix_deck`
  is a complete input deck (run it by hand with `ccx -i name`).

The FE-driven inverse (`fe_inverse`) iterates the six slider inputs on full FE solves.
"""

import importlib.util
import os
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable
from typing import NamedTuple

import jax
import numpy as np

from ..beams import beam
from ..compliant import limb
from ..core.rotation import euler_to_matrix, matrix_to_euler
from ..core.units import KG
from ..design import N_LIMBS, Design
from ..kinematics import as_built_home, home_inputs, jacobian, rigid_ik


SPOKE_STIFFNESS = {"opensees": 1e5, "calculix": 1e5}  # spoke modulus over the strut's
# The platform's compliance shows as 1.1e-5 of the home deflection in OpenSees at 1e5 (measured; it
# falls as 1 / stiffness: 1.1e-3 at 1e3). CalculiX: 0.74 %, 0.65 %, 0.64 % off ours at 1e3, 1e4,
# 1e5 (the rest is its solid expansion).

STUB_LENGTH = 0.1  # CalculiX knot stubs at the sliders, in hinge radii
CALCULIX_TIMEOUT_S = 600  # a ccx run longer than this counts as failed


class FESolution(NamedTuple):
    """An FE solve: pose [mm from home, rad], slider inputs (mm), `converged`, `iterations` (outer
    iterations of an inverse; 1 for forward), `residual` (max |pose - target| in mm/rad for an
    inverse; for an OpenSees forward solve its last displacement-increment norm, nan for
    CalculiX, which prints none to its .dat file) and wall-clock `seconds`."""

    pose: np.ndarray
    inputs: np.ndarray
    converged: bool
    iterations: int
    residual: float
    seconds: float


class FEModes(NamedTuple):
    """An FE modal analysis: the lowest natural frequencies (n_modes,) in Hz, ascending (NaN where
    not found), `converged` (the static solve converged and the eigensolver returned n_modes
    positive eigenvalues) and wall-clock `seconds` (static solve and eigensolve)."""

    frequencies_hz: np.ndarray
    converged: bool
    seconds: float


def opensees_available() -> bool:
    """True where openseespy imports (it raises without Debian's libblas3/liblapack3)."""
    if importlib.util.find_spec("openseespy") is None:
        return False
    try:
        import openseespy.opensees  # noqa: F401
    except (ImportError, RuntimeError):
        return False
    return True


def calculix_available() -> bool:
    """True where the CalculiX solver `ccx` is on the PATH."""
    return shutil.which("ccx") is not None


class _Geometry(NamedTuple):
    """The limb meshes as numpy arrays (computed once per design, outside the FE timings)."""

    fractions: np.ndarray   # (6, n_e + 1) node positions along each limb (as built)
    axes: np.ndarray        # (6, 3, 3) limb frames
    dirs: np.ndarray        # (6, 3) slider directions
    s0: np.ndarray          # (6,) rigid-IK inputs of the drawing's home, mm
    starts: np.ndarray      # (6, 3) slider ends at home, mm
    ends: np.ndarray        # (6, 3) platform ends at (as-built) home, mm
    z0: float               # the drawing's home height of the platform centre, mm
    centre: np.ndarray      # (3,) the platform centre at (as-built) home, mm
    home_rotation: np.ndarray  # (3, 3) the platform's rotation there
    area: np.ndarray        # (6, n_e) mm^2, each limb's (as built: each hinge's radius)
    axial_area: np.ndarray  # (6, n_e) mm^2: EA / E (as built: the struts' stiffness errors)
    inertia: np.ndarray     # (6, n_e) mm^4
    torsion: np.ndarray     # (6, n_e) mm^4
    hinge: bool             # (n_e,) True for hinge elements


def _geometry(design: Design) -> _Geometry:
    """The limbs straight between their ends at (as-built) home, each strut l_s + dL_i long
    (`Design.limb_length_errors`: the FE model draws the as-built strut, with its own
    stiffness)."""
    mesh = limb.limb_mesh(design, beam.PLAIN_COROTATIONAL)
    dirs = np.asarray(mesh.slider_directions)
    s0 = np.asarray(home_inputs(design))
    z0 = float(mesh.home_height)
    home = np.asarray(as_built_home(design))
    rotation = np.asarray(euler_to_matrix(home[3:]))
    centre = home[:3] + np.array([0.0, 0.0, z0])
    nh = design.elements_per_hinge
    lengths = np.asarray(mesh.props.length)
    n_e = lengths.size
    hinge = np.array([e < nh or e >= n_e - nh for e in range(n_e)])
    errors = np.asarray(design.limb_length_errors) if design.as_built else np.zeros(N_LIMBS)
    props = jax.tree_util.tree_map(np.asarray, mesh.props)   # each limb's: (6, n_e, ...)
    props = props._replace(**{f: np.broadcast_to(getattr(props, f), (N_LIMBS, n_e))
                              for f in ("area", "inertia", "torsion")})
    e_mod = np.where(hinge, float(design.hinge_material.youngs_modulus),
                     float(design.strut_material.youngs_modulus))
    axial = np.broadcast_to(props.natural_stiffness[..., 0, 0] * lengths / e_mod, (N_LIMBS, n_e))
    per_limb = lengths[None, :] + errors[:, None] * np.where(hinge, 0.0, 1.0 / (n_e - 2 * nh))
    fractions = np.concatenate([np.zeros((N_LIMBS, 1)), np.cumsum(per_limb, axis=1)], axis=1)
    fractions = (fractions / fractions[:, -1:] if design.as_built
                 else np.broadcast_to(np.asarray(mesh.fractions), fractions.shape))
    return _Geometry(fractions, np.asarray(mesh.axes), dirs, s0,
                     np.asarray(mesh.base_points) + s0[:, None] * dirs,
                     centre + np.asarray(mesh.platform_points) @ rotation.T, z0, centre,
                     rotation, props.area, axial if design.as_built else props.area,
                     props.inertia, props.torsion, hinge)


def _fit_pose(geo: _Geometry, centre, ends):
    """Pose [mm from home, rad] from the displaced centre node (3,) and platform ends (6, 3)."""
    m = geo.ends - geo.centre
    u, _, vt = np.linalg.svd((ends - centre).T @ m)
    fix = np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))])
    rot = u @ fix @ vt @ geo.home_rotation
    return np.concatenate([centre - np.array([0.0, 0.0, geo.z0]),
                           np.asarray(matrix_to_euler(rot))])


def _slider_moves(geo: _Geometry, inputs):
    """(6, 3) displacement of each slider end from home, mm."""
    return (np.asarray(inputs, float) - geo.s0)[:, None] * geo.dirs


def _materials(design: Design):
    h, s = design.hinge_material, design.strut_material
    return ((float(h.youngs_modulus), float(h.shear_modulus), float(h.poisson_ratio)),
            (float(s.youngs_modulus), float(s.shear_modulus), float(s.poisson_ratio)))


# ---------------------------------------------------------------------------------------------
# OpenSees
# ---------------------------------------------------------------------------------------------


class _Masses(NamedTuple):
    """The model's masses: `line` (6, n_e) mass per unit length of each limb element, t/mm, and
    `centre` (6,) node 1's nodal mass [t, t, t, t mm^2, t mm^2, t mm^2]."""

    line: np.ndarray
    centre: np.ndarray


def _masses(design: Design, geo: _Geometry, payload_kg: float) -> _Masses:
    """Limb elements (6, n_e): density of their material (hinge or strut) times area. Node 1:
    the platform, a rigid disc of radius r = `platform_radius` and thickness t =
    `platform_thickness` in the strut material, m = pi r^2 t rho, inertia m (3 r^2 + t^2) / 12
    about x and y and m r^2 / 2 about z (about its centre, base axes), plus the payload (kg), a
    point mass at the centre."""
    rho_h = float(design.hinge_material.density)
    rho_s = float(design.strut_material.density)
    for part, rho in (("hinge", rho_h), ("strut", rho_s)):
        if np.isnan(rho):
            raise ValueError(f"Design.{part}_material.density is not given (NaN): a modal "
                             "analysis needs the densities (t/mm^3)")
    r, t = float(design.platform_radius), float(design.platform_thickness)
    m = np.pi * r**2 * t * rho_s
    tilt = m * (3 * r**2 + t**2) / 12
    total = m + float(payload_kg) * KG
    return _Masses(np.where(geo.hinge, rho_h, rho_s) * geo.area,
                   np.array([total, total, total, tilt, tilt, 0.5 * m * r**2]))


def _opensees_commands(design: Design, geo: _Geometry, inputs, load, steps: int, tol: float,
                       masses: _Masses = None):
    """The model as a list of (openseespy command, args); the last is `analyze`. With `masses`,
    the limb elements carry consistent masses (`-mass`, `-cMass`; the stiff spokes none) and node
    1 the platform's nodal mass (ignored by the static analysis)."""
    hinge, strut = _materials(design)
    n_e = geo.fractions.shape[1] - 1
    cmds = [("wipe", ()), ("model", ("basic", "-ndm", 3, "-ndf", 6)),
            ("node", (1, *map(float, geo.centre)))]
    if masses is not None:
        cmds.append(("mass", (1, *map(float, masses.centre))))
    tag, element, ends, sliders = 2, 1, [], []
    for i in range(N_LIMBS):
        cmds.append(("geomTransf", ("Corotational", i + 1, *map(float, geo.axes[i][:, 2]))))
        first = tag
        for f in geo.fractions[i]:
            cmds.append(("node", (tag, *map(float, geo.starts[i] + f * (geo.ends[i] -
                                                                          geo.starts[i])))))
            tag += 1
        sliders.append(first)
        ends.append(tag - 1)
        for e in range(n_e):
            e_mod, g_mod, _ = hinge if geo.hinge[e] else strut
            mass = () if masses is None else ("-mass", float(masses.line[i, e]), "-cMass")
            cmds.append(("element", ("elasticBeamColumn", element, first + e, first + e + 1,
                                     float(geo.axial_area[i, e]), e_mod, g_mod,
                                     float(geo.torsion[i, e]), float(geo.inertia[i, e]),
                                     float(geo.inertia[i, e]), i + 1,
                                     *mass)))
            element += 1
    k = SPOKE_STIFFNESS["opensees"]
    strut_e = n_e // 2
    a, i_s, j_s = (float(geo.area[0, strut_e]), float(geo.inertia[0, strut_e]),
                   float(geo.torsion[0, strut_e]))
    for i, end in enumerate(ends):
        vec = np.cross(geo.ends[i] - geo.centre, [0.0, 0.0, 1.0])
        unit = vec / np.linalg.norm(vec)
        cmds.append(("geomTransf", ("Corotational", 100 + i, *map(float, unit))))
        cmds.append(("element", ("elasticBeamColumn", element, 1, end, a, k * strut[0],
                                 k * strut[1], j_s, i_s, i_s, 100 + i)))
        element += 1
    cmds += [("timeSeries", ("Linear", 1)), ("pattern", ("Plain", 1, 1))]
    for node, move in zip(sliders, _slider_moves(geo, inputs), strict=True):
        for dof in range(6):
            cmds.append(("sp", (node, dof + 1, float(move[dof]) if dof < 3 else 0.0)))
    cmds.append(("load", (1, *map(float, load))))
    # Lagrange multipliers for the imposed slider motions: the Transformation handler failed or
    # diverged on 1 to 3 of 8 workspace poses (measured); the Plain handler ignores them. The
    # test is on the displacement increment: the unbalance has a round-off floor with stiff spokes.
    cmds += [("constraints", ("Lagrange",)), ("numberer", ("RCM",)),
             ("system", ("SparseGeneral",)), ("test", ("NormDispIncr", tol, 50)),
             ("algorithm", ("Newton",)), ("integrator", ("LoadControl", 1.0 / steps)),
             ("analysis", ("Static",)), ("analyze", (steps,))]
    return cmds, ends


# The eigensolve after the static one: the static analysis's Lagrange multipliers (rows with no
# mass) make ARPACK crash the process (segmentation fault) and '-fullGenLapack' fail (the
# multipliers' DOF groups have no node), so the analysis is rebuilt with the Transformation
# handler, which eliminates the clamped slider dofs (their sp constraints) instead; every free dof
# then has mass. The Penalty handler (1e12 or 1e16) gave the same frequencies to 7 digits, and
# '-fullGenLapack' (dense, the reference) the Transformation handler's to 1e-7 (measured, the
# paper's design (a), home and loaded). The eigenproblem is that of the tangent (Corotational,
# with its geometric stiffness) at the converged static state.
_EIGEN_SETUP = [("wipeAnalysis", ()), ("constraints", ("Transformation",)),
                ("numberer", ("RCM",))]
_EIGEN_SOLVER = "-genBandArpack"


def opensees_script(design: Design, inputs, load=None, steps: int = 1, tol: float = 1e-10,
                    n_modes: int = 0, payload_kg: float = 0.0) -> str:
    """The OpenSees model for slider inputs (6,) mm and a wrench [N, N mm] as a standalone Python
    script (needs openseespy) that analyses it and prints the displaced platform nodes. With
    `n_modes` > 0 the model carries the masses of `opensees_modes` (payload in kg) and the script
    then prints the lowest `n_modes` natural frequencies (Hz) at the equilibrium."""
    load = np.zeros(6) if load is None else np.asarray(load, float)
    geo = _geometry(design)
    masses = _masses(design, geo, payload_kg) if n_modes > 0 else None
    cmds, ends = _opensees_commands(design, geo, inputs, load, steps, tol, masses)
    lines = ["# hexaflex mechanism in OpenSees: platform centre is node 1; written by "
             "mechanism.verify.fe.opensees_script", "import openseespy.opensees as ops", ""]
    lines += [f"ops.{name}({', '.join(map(repr, args))})" for name, args in cmds[:-1]]
    lines += [f"ok = ops.analyze({steps}) == 0", "print('converged', ok)",
              f"for n in [1] + {ends}:",
              "    print(n, [c + u for c, u in zip(ops.nodeCoord(n), ops.nodeDisp(n)[:3])])"]
    if n_modes > 0:
        lines += ["# modes: mass in t, t mm^2; eigenvalues in 1/s^2"]
        lines += [f"ops.{name}({', '.join(map(repr, args))})" for name, args in _EIGEN_SETUP]
        lines += [f"eigenvalues = ops.eigen({_EIGEN_SOLVER!r}, {int(n_modes)})",
                  "print('frequencies (Hz)', [lam ** 0.5 / (2 * 3.141592653589793) "
                  "for lam in eigenvalues])"]
    return "\n".join(lines) + "\n"


def _opensees_static(design: Design, geo: _Geometry, inputs, load, steps: int, tol: float,
                     masses: _Masses = None):
    """Builds and solves the model in `steps` load steps, where that fails in 4 and then 16 times
    as many: (converged, platform end node numbers)."""
    import openseespy.opensees as ops
    for n in (steps, 4 * steps, 16 * steps):
        cmds, ends = _opensees_commands(design, geo, inputs, load, n, tol, masses)
        for name, args in cmds:
            out = getattr(ops, name)(*args)
        if out == 0:
            break
    return out == 0, ends


def opensees_forward(design: Design, inputs, load=None, steps: int = 1, tol: float = 1e-10,
                     geo: _Geometry = None) -> FESolution:
    """Platform pose for slider inputs (6,) mm under `load` [N, N mm] (default zero), in OpenSees.

    `tol`: the Newton test on the 2-norm of the solution increment per load step (mm, rad, and the
    increments of the slider constraints' Lagrange multipliers, N);
    `steps` load steps (one converged on every workspace pose tried), where they fail 4 and then
    16 times as many. Wipes any OpenSees model open in this process.
    """
    import openseespy.opensees as ops
    load = np.zeros(6) if load is None else np.asarray(load, float)
    geo = _geometry(design) if geo is None else geo
    t0 = time.perf_counter()
    ok, ends = _opensees_static(design, geo, inputs, load, steps, tol)
    centre = np.array(ops.nodeCoord(1)) + np.array(ops.nodeDisp(1)[:3])
    moved = np.array([np.array(ops.nodeCoord(n)) + np.array(ops.nodeDisp(n)[:3]) for n in ends])
    residual = float(ops.testNorm()[-1]) if ok else float("inf")
    return FESolution(_fit_pose(geo, centre, moved), np.asarray(inputs, float), ok, 1, residual,
                      time.perf_counter() - t0)


def opensees_forward_many(design: Design, inputs, load=None, steps: int = 1,
                          tol: float = 1e-10) -> list:
    """`opensees_forward` at each row of slider inputs (n, 6) mm, the model's geometry built
    once: a list of n `FESolution`s."""
    geo = _geometry(design)
    return [opensees_forward(design, q, load, steps, tol, geo)
            for q in np.asarray(inputs, float).reshape(-1, 6)]


def opensees_modes(design: Design, inputs, load=None, payload_kg: float = 0.0,
                   n_modes: int = 12, steps: int = 1, tol: float = 1e-10,
                   geo: _Geometry = None) -> FEModes:
    """The lowest `n_modes` natural frequencies (Hz) of the mechanism at slider inputs (6,) mm
    under `load` [N, N mm] (default zero), sliders clamped, in OpenSees.

    The static solve is `opensees_forward`'s (`steps`, `tol`; geometric nonlinearity); then the
    eigenproblem K phi = lambda M phi of the tangent K at that equilibrium (with the geometric
    stiffness of the preload), f = sqrt(lambda) / (2 pi), lambda in 1/s^2 (mm, N, s: mass in t).
    Masses: each limb element's consistent mass (`-cMass`, rho A per unit length, rho of its
    material in t/mm^3: OpenSees' ElasticBeam3d consistent mass is the Hermitian translational one
    plus the torsional rho L (J / A) / 3, / 6, no rotary inertia of the bending rotations, as our
    model with `rotary_inertia=False`); the spokes none; the platform a rigid disc of radius
    `platform_radius` and thickness `platform_thickness` in the strut material, plus a point
    payload of `payload_kg` (kg) at its centre, lumped on the centre node 1. That nodal mass is
    diagonal in the base axes, so this holds for poses at zero platform orientation (the small
    rotation under load is neglected). OpenSees' Corotational transformation turns the element
    masses by the elements' initial frames (R0), ours (`mechanism.compliant.modes`) by the corotated
    ones: at the paper's design (a), pose [1, 0.5, 0, 0, 0, 0] mm under -27 N along z, no payload,
    the frequencies are 1.3e-4 apart, 1.4e-5 with ours turned by the initial frames; 5e-6 at home
    (the spokes' compliance; measured).

    `converged`: the static solve converged and the eigensolver returned `n_modes` positive
    eigenvalues; frequencies are NaN where it did not. Raises ValueError where a material's
    density is not given (NaN) or `n_modes` is not below the model's free dofs. Wipes any
    OpenSees model open in this process.
    """
    import openseespy.opensees as ops
    load = np.zeros(6) if load is None else np.asarray(load, float)
    geo = _geometry(design) if geo is None else geo
    masses = _masses(design, geo, payload_kg)
    free = 6 * (1 + N_LIMBS * (geo.fractions.shape[1] - 1))  # the sliders' nodes are clamped
    if not 1 <= n_modes < free:
        raise ValueError(f"n_modes must lie in 1 .. {free - 1} (the model has {free} free "
                         f"dofs), got {n_modes}")
    t0 = time.perf_counter()
    ok, _ = _opensees_static(design, geo, inputs, load, steps, tol, masses)
    eigenvalues = np.full(n_modes, np.nan)
    if ok:
        for name, args in _EIGEN_SETUP:
            getattr(ops, name)(*args)
        try:
            eigenvalues = np.asarray(ops.eigen(_EIGEN_SOLVER, int(n_modes)), float)
        except Exception:  # openseespy's OpenSeesError, which it does not export
            ok = False
    ok = ok and eigenvalues.shape == (n_modes,) and bool(np.all(eigenvalues > 0))
    positive = np.where(eigenvalues > 0, eigenvalues, np.nan)
    return FEModes(np.sqrt(positive) / (2 * np.pi), ok, time.perf_counter() - t0)


# ---------------------------------------------------------------------------------------------
# CalculiX
# ---------------------------------------------------------------------------------------------


def calculix_deck(design: Design, inputs, load=None, name: str = "hexaflex",
                  geo: _Geometry = None, extensions=None) -> str:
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
    geo = _geometry(design) if geo is None else geo
    hinge, strut = _materials(design)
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
    for node, move in zip(sliders, _slider_moves(geo, inputs), strict=True):
        out += [f"{node}, {dof + 1}, {dof + 1}, {move[dof]:.12g}" for dof in range(3)]
        out.append(f"{node}, 4, 6, 0.0")
    if np.any(load != 0.0):
        out.append("*CLOAD")
        out += [f"1, {dof + 1}, {load[dof]:.12g}" for dof in range(6) if load[dof] != 0.0]
    if np.any(strain != 0.0):
        out += ["*TEMPERATURE", "NALL, 1.0"]
    out += ["*NODE PRINT, NSET=PLATFORM", "U", "*END STEP"]
    return "\n".join(out) + "\n"


def _read_displacements(dat: str):
    """The last `displacements` block of a CalculiX .dat file: {node: (3,) mm}."""
    blocks = dat.split(" displacements (vx,vy,vz)")[1:]
    if not blocks:
        return {}
    values = {}
    for line in blocks[-1].splitlines()[1:]:
        parts = line.split()
        if not parts:
            if values:
                break
            continue
        values[int(parts[0])] = np.array([float(v) for v in parts[1:4]])
    return values


def calculix_forward(design: Design, inputs, load=None, workdir=None,
                     geo: _Geometry = None, extensions=None) -> FESolution:
    """Platform pose for slider inputs (6,) mm and strut extensions (6,) mm (default none; see
    `calculix_deck`) under `load` [N, N mm], in CalculiX.

    Writes `hexaflex.inp` to `workdir` (default a temporary folder, removed after), runs `ccx`
    and reads the platform nodes back. Not converged where ccx reports an error.
    """
    geo = _geometry(design) if geo is None else geo
    ok, dat, seconds = run_ccx(calculix_deck(design, inputs, load, geo=geo,
                                              extensions=extensions), workdir)
    u = _read_displacements(dat)
    n_e = geo.fractions.shape[1] - 1
    end_nodes = [1000 * (i + 1) + 2 * n_e for i in range(N_LIMBS)]
    if not (ok and all(n in u for n in [1] + end_nodes)):
        nan = np.full(6, np.nan)
        return FESolution(nan, np.asarray(inputs, float), False, 1, float("inf"), seconds)
    centre = geo.centre + u[1]
    moved = geo.ends + np.stack([u[n] for n in end_nodes])
    return FESolution(_fit_pose(geo, centre, moved), np.asarray(inputs, float), True, 1,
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
    e_mod, g_mod, nu = _materials(design)[0]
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
        u = _read_displacements(dat)
        if not ok or tip not in u:
            raise RuntimeError(f"CalculiX failed on the hinge cantilever ({case})")
        if case == "torsion":
            response = -(u[901][1] - u[tip][1]) / stub  # twist about x from the stub's swing
        else:
            response = u[tip][dof - 1]
        ratios[case] = float(size / response / theory[case])
    return ratios


def error_ratio(achieved, target, platform_radius):
    """Max error ratio of an achieved pose against its target (dimensionless): max over
    components of |achieved - target| / max over components of |target|, rotations (rad)
    multiplied by `platform_radius` (mm) so that all six are lengths."""
    scale = np.array([1.0, 1.0, 1.0] + [float(platform_radius)] * 3)
    size = np.max(np.abs(np.asarray(target) * scale))
    if size == 0.0:
        raise ValueError("error ratio of the home pose is undefined (target is zero)")
    return float(np.max(np.abs((np.asarray(achieved) - target) * scale)) / size)


# ---------------------------------------------------------------------------------------------
# FE-driven inverse
# ---------------------------------------------------------------------------------------------


def fe_inverse(forward: Callable[..., FESolution], design: Design, pose, load=None,
               pose_tol: float = 1e-9, max_iterations: int = 30) -> FESolution:
    """Slider inputs (6,) mm that put the loaded platform on `pose` [mm, rad] in an FE code.

    `forward(design, inputs, load, geo=...)` is one full FE solve (`opensees_forward`,
    `calculix_forward`). Quasi-Newton on the inputs from rigid IK, s <- s - J (pose(s) - pose),
    J starting as d(rigid IK)/d(pose) with Broyden updates, until max |pose(s) - pose| <
    pose_tol (mm and rad). `seconds` counts the FE solves only.
    """
    pose = np.asarray(pose, float)
    geo = _geometry(design)
    inputs = np.asarray(rigid_ik(design, pose)[0], float)
    jac = np.asarray(jacobian(design, pose))
    error, converged, previous, seconds = np.inf, False, None, 0.0
    for it in range(1, max_iterations + 1):
        fe = forward(design, inputs, load, geo=geo)
        seconds += fe.seconds
        if not fe.converged:
            break
        diff = fe.pose - pose
        error = float(np.max(np.abs(diff)))
        if error < pose_tol:
            converged = True
            break
        if it == max_iterations:
            break
        if previous is not None:  # Broyden's update of the inverse Jacobian
            ds, dpose = inputs - previous[0], diff - previous[1]
            jac = jac + np.outer(ds - jac @ dpose, dpose) / (dpose @ dpose)
        previous = (inputs, diff)
        inputs = inputs - jac @ diff
    # The inputs returned are those of the returned pose and residual.
    return FESolution(fe.pose, inputs, converged, it, error, seconds)
