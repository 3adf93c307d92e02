"""The mechanism in OpenSees (`openseespy`; Debian libblas3 and liblapack3): elasticBeamColumn
elements with Corotational transformations (Euler-Bernoulli, a linear local strain), the static
solve under slider motions and a platform wrench, a runnable script of the model, and the
modal analysis of its tangent at the static equilibrium (`opensees_modes`). Mesh and pose
read-back: `fe_model`.
"""

import importlib.util
import time
from typing import NamedTuple

import numpy as np

from ..core.units import KG
from ..design import N_LIMBS, Design
from .fe_model import (
    SPOKE_STIFFNESS,
    FEGeometry,
    FEModes,
    FESolution,
    fe_geometry,
    fe_materials,
    fit_pose,
    slider_moves,
)


def opensees_available() -> bool:
    """True where openseespy imports (it raises without Debian's libblas3/liblapack3)."""
    if importlib.util.find_spec("openseespy") is None:
        return False
    try:
        import openseespy.opensees  # noqa: F401
    except (ImportError, RuntimeError):
        return False
    return True


class _Masses(NamedTuple):
    """The model's masses: `line` (6, n_e) mass per unit length of each limb element, t/mm, and
    `centre` (6,) node 1's nodal mass [t, t, t, t mm^2, t mm^2, t mm^2]."""

    line: np.ndarray
    centre: np.ndarray


def _masses(design: Design, geo: FEGeometry, payload_kg: float) -> _Masses:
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


def _opensees_commands(design: Design, geo: FEGeometry, inputs, load, steps: int, tol: float,
                       masses: _Masses = None):
    """The model as a list of (openseespy command, args); the last is `analyze`. With `masses`,
    the limb elements carry consistent masses (`-mass`, `-cMass`; the stiff spokes none) and node
    1 the platform's nodal mass (ignored by the static analysis)."""
    hinge, strut = fe_materials(design)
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
    for node, move in zip(sliders, slider_moves(geo, inputs), strict=True):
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
    geo = fe_geometry(design)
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


def _opensees_static(design: Design, geo: FEGeometry, inputs, load, steps: int, tol: float,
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
                     geo: FEGeometry = None) -> FESolution:
    """Platform pose for slider inputs (6,) mm under `load` [N, N mm] (default zero), in OpenSees.

    `tol`: the Newton test on the 2-norm of the solution increment per load step (mm, rad, and the
    increments of the slider constraints' Lagrange multipliers, N);
    `steps` load steps (one converged on every workspace pose tried), where they fail 4 and then
    16 times as many. Wipes any OpenSees model open in this process.
    """
    import openseespy.opensees as ops
    load = np.zeros(6) if load is None else np.asarray(load, float)
    geo = fe_geometry(design) if geo is None else geo
    t0 = time.perf_counter()
    ok, ends = _opensees_static(design, geo, inputs, load, steps, tol)
    centre = np.array(ops.nodeCoord(1)) + np.array(ops.nodeDisp(1)[:3])
    moved = np.array([np.array(ops.nodeCoord(n)) + np.array(ops.nodeDisp(n)[:3]) for n in ends])
    residual = float(ops.testNorm()[-1]) if ok else float("inf")
    return FESolution(fit_pose(geo, centre, moved), np.asarray(inputs, float), ok, 1, residual,
                      time.perf_counter() - t0)


def opensees_forward_many(design: Design, inputs, load=None, steps: int = 1,
                          tol: float = 1e-10) -> list:
    """`opensees_forward` at each row of slider inputs (n, 6) mm, the model's geometry built
    once: a list of n `FESolution`s."""
    geo = fe_geometry(design)
    return [opensees_forward(design, q, load, steps, tol, geo)
            for q in np.asarray(inputs, float).reshape(-1, 6)]


def opensees_modes(design: Design, inputs, load=None, payload_kg: float = 0.0,
                   n_modes: int = 12, steps: int = 1, tol: float = 1e-10,
                   geo: FEGeometry = None) -> FEModes:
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
    geo = fe_geometry(design) if geo is None else geo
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
