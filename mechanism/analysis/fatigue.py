"""Fatigue life: the stress cycles of every hinge and strut over the stage's moves, a mean-stress
correction, and S-N curves of the two materials.

A cycle is a move from a rest (home by default) to a pose and back ("each": one cycle per pose,
the workspace's cycle), or one pass through a trajectory and back to its start ("sequence").
At every element end the outer fibre's stress is taken around the circumference (32 points, and
the fibres in line with the moments of the states, so that a plane bending cycle is caught
exactly): normal stress sigma = N / A + (M . u) c / I, shear tau = T c / J (transverse shear, nil
at the outer fibre of bending, is left out). For each fibre the alternating and mean components
of sigma and tau over the cycle, their von Mises equivalents (sqrt(s^2 + 3 t^2), the mean too:
unsigned, so a compressive mean earns no credit), and the modified Goodman line give the
equivalent fully reversed amplitude

    sigma_ar = sigma_a / (1 - sigma_m / S_u)

(Shigley's Mechanical Engineering Design, 10th ed., Sec. 6-12 (Goodman) and 6-14 (von Mises
components of combined loading)); the S-N curve gives its life, the worst fibre the part's. A
"sequence" takes, per fibre, the extremes over the trajectory as one cycle a pass (the smaller
reversals inside it are not counted: exact for a path out and back along a line, unconservative
for a path that wanders: count its legs as separate "each" cycles then).

The S-N curves (`SNCurve`) are straight in log-log (Basquin) through 0.9 S_u at 1e3 cycles (the
estimate of the high-stress end for bending: Juvinall and Marshek, Fundamentals of Machine
Component Design, 5th ed., Sec. 8.4; Shigley Sec. 6-7, f = 0.9) and the material's published
fatigue strength at its reference life, and go on falling beyond it: neither copper beryllium nor
aluminium has an endurance limit, and the extrapolated line is the conservative reading. Units:
stresses MPa, lives in cycles.
"""

from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import reference
from ..beams.beam import BeamModel
from ..compliant import limb as limb_mod
from ..compliant.equilibrium import solve_inverse
from ..core import batching
from ..core.newton import SolverConfig
from ..core.solution import Result, describe
from ..design import BERYLLIUM_BRONZE_YIELD, HARD_ALUMINIUM_YIELD, Design
from .workspace import StressLimitedWorkspace, stress_limited_workspace


LOW_CYCLES = 1e3
"""The S-N curve's high-stress end, cycles: 0.9 S_u there (see the module docstring)."""

RING = 32
"""Fibres sampled around each element end's circumference, besides those in line with the
states' moments."""


@dataclass(frozen=True)
class SNCurve:
    """A material's stress-life curve, fully reversed (R = -1), log-log straight (Basquin):
    S(N) = S_ref (N / N_ref)^b through (1e3, 0.9 S_u) and (N_ref, S_ref).

    Attributes:
        name: The material and temper.
        ultimate: Tensile strength S_u, MPa (the Goodman line's intercept).
        reference_strength: Fatigue strength S_ref at `reference_cycles`, MPa.
        reference_cycles: N_ref, cycles.
        source: Where the two strengths come from.
    """

    name: str
    ultimate: float
    reference_strength: float
    reference_cycles: float
    source: str

    def __post_init__(self):
        if not (0 < self.reference_strength < 0.9 * self.ultimate
                and self.reference_cycles > LOW_CYCLES):
            raise ValueError(f"SNCurve {self.name}: needs 0 < reference_strength < 0.9 ultimate "
                             f"and reference_cycles > {LOW_CYCLES:g}")

    @property
    def exponent(self) -> float:
        """Basquin's exponent b (negative)."""
        return float(np.log(self.reference_strength / (0.9 * self.ultimate))
                     / np.log(self.reference_cycles / LOW_CYCLES))

    def strength(self, cycles):
        """The fully reversed amplitude (MPa) that fails at `cycles` (>= 1e3)."""
        cycles = np.asarray(cycles, np.float64)
        if np.any(~(cycles >= LOW_CYCLES)):
            raise ValueError(f"cycles must be at least {LOW_CYCLES:g} (the curve's high-stress "
                             f"end), got {cycles}")
        return self.reference_strength * (cycles / self.reference_cycles) ** self.exponent

    def cycles(self, amplitude):
        """The life (cycles) at fully reversed `amplitude` (MPa): inf at zero; lives below 1e3
        (above the curve's end) are returned as they extrapolate, `Fatigue.outside_curve` says
        so."""
        amplitude = np.asarray(amplitude, np.float64)
        with np.errstate(divide="ignore"):
            return self.reference_cycles * (amplitude / self.reference_strength) ** (
                1.0 / self.exponent)


C17200_TF00 = SNCurve(
    "beryllium bronze C17200, TF00 (AT) rod", ultimate=1034.0, reference_strength=240.0,
    reference_cycles=1e8,
    source="S_u: 150 ksi, ASTM B196/B196M minimum tensile strength after precipitation heat "
           "treatment (TF00), the specification that gives the toolkit's 862 MPa yield; S_ref: "
           "35 ksi at 1e8 cycles, rotating beam, the lower end of the fatigue strength listed "
           "for TF00 rod and bar in Brush Wellman (now Materion), Guide to Copper Beryllium "
           "(2002)")

AL2024_T4 = SNCurve(
    "hard aluminium 2024-T4 rod", ultimate=427.0, reference_strength=138.0,
    reference_cycles=5e8,
    source="S_u: 62 ksi, ASTM B211 minimum tensile strength of 2024-T4 rod (the specification "
           "of the toolkit's 290 MPa yield); S_ref: 20 ksi at 5e8 cycles, R. R. Moore rotating "
           "beam, the fatigue strength of 2024-T4 in ASM Handbook Vol. 2 (1990), 'Properties of "
           "wrought aluminum alloys', and Aluminum Association, Aluminum Standards and Data")


def _curve(part, given, material):
    if given is not None:
        return given
    y = float(material.yield_strength)
    known = {BERYLLIUM_BRONZE_YIELD: C17200_TF00, HARD_ALUMINIUM_YIELD: AL2024_T4}.get(y)
    if known is None:
        raise ValueError(f"no S-N curve is known for the {part} material (yield {y} MPa): pass "
                         f"{part}_curve=SNCurve(...)")
    return known


def curves_for(design: Design, hinge: SNCurve | None = None, strut: SNCurve | None = None):
    """The hinge's and strut's S-N curves: those given, else the toolkit's curve of the paper's
    material where the design's yield strength is that material's (C17200_TF00 for 862 MPa,
    AL2024_T4 for 290 MPa). Raises ValueError for another material without a curve."""
    return (_curve("hinge", hinge, design.hinge_material),
            _curve("strut", strut, design.strut_material))


def goodman(amplitude, mean, ultimate):
    """The fully reversed amplitude equivalent to `amplitude` about `mean` (MPa) on the modified
    Goodman line, sigma_a / (1 - sigma_m / S_u), for mean >= 0 (a compressive mean is taken as
    zero); inf where the mean reaches S_u."""
    amplitude, mean = np.asarray(amplitude, np.float64), np.asarray(mean, np.float64)
    room = 1.0 - np.maximum(mean, 0.0) / ultimate
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(room > 0, amplitude / np.where(room > 0, room, 1.0), np.inf)


def peak_for_life(curve: SNCurve, cycles: float) -> float:
    """The peak von Mises stress (MPa) of a cycle from a stress-free rest (0 -> peak -> 0, plane
    bending) that lasts `cycles`: sigma_a = sigma_m = peak / 2 on the Goodman line,
    peak = 2 S(N) / (1 + S(N) / S_u)."""
    s = float(curve.strength(cycles))
    return 2.0 * s / (1.0 + s / curve.ultimate)


@batching.jit
def _section_forces(design, eq):
    """Axial force N (n, 6, n_e), end moments M (n, 6, n_e, 2, 2) in the element axes (y, z),
    torque T (n, 6, n_e), N and N*mm; and the sections' c, A, I, J (6, n_e) mm, mm^2, mm^4."""
    mesh = limb_mod.limb_mesh(design, eq.model)

    def one(limbs, inputs, centre, rotation, extensions):
        _, f = limb_mod.element_forces(mesh, limbs, inputs, centre, rotation, extensions)
        return f[..., 0], jnp.stack([f[..., 2:4], f[..., 5:7]], axis=-2), f[..., 4]

    axial, moments, torque = jax.vmap(one)(eq.limbs, eq.inputs, eq.centre, eq.rotation,
                                           eq.extensions)
    shape = axial.shape[1:]
    p = mesh.props
    props = tuple(jnp.broadcast_to(x, shape)
                  for x in (p.outer_radius, p.area, p.inertia, p.torsion))
    return axial, moments, torque, props


def _fibre_directions(moments):
    """Unit fibre directions (..., K, 2): the ring, +-each state's moment (moments (..., s, 2)
    for s states, here per element end) and, for up to 4 states, their differences."""
    phi = 2 * np.pi * np.arange(RING) / RING
    ring = np.broadcast_to(np.stack([np.cos(phi), np.sin(phi)], -1),
                           moments.shape[:-2] + (RING, 2))
    norm = np.linalg.norm(moments, axis=-1, keepdims=True)
    along = np.where(norm > 0, moments / np.where(norm > 0, norm, 1.0), 0.0)
    if moments.shape[-2] > 4:
        return np.concatenate([ring, along, -along], axis=-2)
    # the fibres in line with the moments' differences too (a cycle's range peaks there)
    diffs = moments[..., :, None, :] - moments[..., None, :, :]
    dn = np.linalg.norm(diffs, axis=-1, keepdims=True)
    dunit = np.where(dn > 0, diffs / np.where(dn > 0, dn, 1.0), 0.0)
    dunit = dunit.reshape(moments.shape[:-2] + (-1, 2))
    return np.concatenate([ring, along, -along, dunit], axis=-2)


class Fatigue(NamedTuple):
    """Fatigue of the stage's cycles (`fatigue_life`), batched over the cycles (leading n).

    Attributes:
        life: (n,) cycles to failure of the weakest part (inf where nothing cycles; NaN where a
            solve failed).
        hinge_life: (n, 6, 2) each limb's base and platform hinge, cycles.
        strut_life: (n, 6) each strut, cycles.
        hinge_amplitude: (n, 6, 2) the worst fibre's equivalent fully reversed amplitude
            (Goodman), MPa.
        strut_amplitude: (n, 6) the same for the struts, MPa.
        governing: (n,) "hinge" or "strut": which part has the least life.
        outside_curve: (n,) a life below 1e3 cycles (extrapolated beyond the S-N curve's end).
        peak_hinge_stress: (n, m, 6, 2) the stress history: peak von Mises stress of each hinge
            at each state of each cycle (m = 2: rest, pose for "each"; the trajectory for
            "sequence"), MPa.
        peak_strut_stress: (n, m, 6) the same for the struts, MPa.
        result: (n,) `Result` bits of the solves (a cycle with a failed solve has NaN life).
        curves: (hinge, strut) `SNCurve`.
    """

    life: np.ndarray
    hinge_life: np.ndarray
    strut_life: np.ndarray
    hinge_amplitude: np.ndarray
    strut_amplitude: np.ndarray
    governing: np.ndarray
    outside_curve: np.ndarray
    peak_hinge_stress: np.ndarray
    peak_strut_stress: np.ndarray
    result: np.ndarray
    curves: tuple


def cycle_amplitudes(axial, moments, torque, props, ultimate):
    """The worst fibre's Goodman-equivalent amplitude (MPa) of each element over a cycle through
    m states: axial (m, ...), moments (m, ..., 2 ends, 2), torque (m, ...) in N, N*mm; props
    (c, A, I, J) broadcasting against (...); ultimate (...) MPa. The cycle per fibre runs between
    its extreme stresses over the states. Returns (...)."""
    c, area, inertia, torsion = (np.asarray(x)[..., None, None] for x in props)
    dirs = _fibre_directions(np.moveaxis(moments, 0, -2))          # (..., 2, K, 2)
    sigma = (np.asarray(axial)[..., None, None] / area
             + np.einsum("m...ej,...ekj->m...ek", moments, dirs) * c / inertia)
    tau = np.asarray(torque)[..., None, None] * c / torsion
    s_a, s_m = 0.5 * (sigma.max(0) - sigma.min(0)), 0.5 * (sigma.max(0) + sigma.min(0))
    t_a, t_m = 0.5 * (tau.max(0) - tau.min(0)), 0.5 * (tau.max(0) + tau.min(0))
    amplitude = np.sqrt(s_a**2 + 3 * t_a**2)
    mean = np.sqrt(s_m**2 + 3 * t_m**2)
    return goodman(amplitude, mean, np.asarray(ultimate)[..., None, None]).max(axis=(-2, -1))


def _check_poses(name, poses):
    poses = np.asarray(poses, np.float64)
    if poses.ndim != 2 or poses.shape[1] != 6 or not np.all(np.isfinite(poses)):
        raise ValueError(f"{name} must be finite poses (n, 6) [mm, rad], got shape {poses.shape}")
    return poses


def fatigue_life(design: Design, poses, load=None, rest=None, cycle: str = "each",
                 hinge_curve: SNCurve | None = None, strut_curve: SNCurve | None = None,
                 config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
                 model: BeamModel = BeamModel()) -> Fatigue:  # noqa: B008
    """Cycles to failure of the stage moving under `load` (a platform wrench (6,) [N, N*mm],
    default the paper's 27 N payload) between compliant-inverse equilibria at `poses` (n, 6)
    [mm, rad].

    Args:
        rest: The rest pose (6,) of the "each" cycles (default home).
        cycle: "each": every pose is a cycle rest -> pose -> rest (life per pose); "sequence":
            the poses are a trajectory repeated as one cycle (life (1,); see the module
            docstring for how it is counted).
        hinge_curve, strut_curve: S-N curves (default `curves_for`).

    Raises:
        ValueError: for poses not finite (n, 6); a pose the stage cannot be positioned at (its
            inverse unconverged, unreachable or beyond the strokes), named by its index; an
            unknown `cycle`; a material without a curve.
    """
    if cycle not in ("each", "sequence"):
        raise ValueError(f"cycle must be 'each' or 'sequence', got {cycle!r}")
    poses = _check_poses("poses", poses)
    load = reference.paper_load() if load is None else np.asarray(load, np.float64)
    rest = np.zeros(6) if rest is None else _check_poses("rest", np.reshape(rest, (1, 6)))[0]
    hinge_curve, strut_curve = curves_for(design, hinge_curve, strut_curve)
    states = np.concatenate([rest[None], poses]) if cycle == "each" else poses
    eq = solve_inverse(design, states, load, config=config, model=model)
    beyond = int(Result.OUTSIDE_STROKE | Result.UNREACHABLE)
    bad = ~np.asarray(eq.converged) | (np.asarray(eq.result) & beyond != 0)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        name, index = ("rest", None) if cycle == "each" and k == 0 else (
            "poses", k - (cycle == "each"))
        what = name if index is None else f"{name}[{index}]"
        raise ValueError(f"{what} ({states[k].tolist()}): {describe(int(eq.result[k]))} (the "
                         f"stage cannot be positioned there under the load)")
    axial, moments, torque, props = (jax.tree_util.tree_map(np.asarray, x)
                                     for x in _section_forces(design, eq))
    nh = design.elements_per_hinge
    n_e = axial.shape[-1]
    hinge = np.zeros(n_e, bool)
    hinge[:nh] = hinge[n_e - nh:] = True
    ultimate = np.where(hinge, hinge_curve.ultimate, strut_curve.ultimate)
    if cycle == "each":
        index = np.stack([np.zeros(len(poses), int), np.arange(1, len(poses) + 1)])  # (2, n)
    else:
        index = np.arange(len(poses))[:, None]                                      # (m, 1)
    amp = cycle_amplitudes(axial[index], moments[index], torque[index], props, ultimate)
    hinge_amp = np.stack([amp[..., :nh].max(-1), amp[..., n_e - nh:].max(-1)], axis=-1)
    strut_amp = amp[..., nh:n_e - nh].max(-1)
    hinge_life, strut_life = hinge_curve.cycles(hinge_amp), strut_curve.cycles(strut_amp)
    h_min, s_min = hinge_life.min(axis=(-2, -1)), strut_life.min(axis=-1)
    life = np.minimum(h_min, s_min)
    peak_h = np.moveaxis(np.asarray(eq.hinge_stress)[index], 0, 1)
    peak_s = np.moveaxis(np.asarray(eq.strut_stress)[index], 0, 1)
    codes = np.bitwise_or.reduce(np.asarray(eq.result)[index], axis=0).astype(np.int64)
    return Fatigue(life, hinge_life, strut_life, hinge_amp, strut_amp,
                   np.where(s_min < h_min, "strut", "hinge"), life < LOW_CYCLES, peak_h, peak_s,
                   codes, (hinge_curve, strut_curve))


class FatigueWorkspace(NamedTuple):
    """The fatigue-limited workspace for a life (`fatigue_limited_workspace`).

    Attributes:
        workspace: `StressLimitedWorkspace` with the allowable replaced by `allowable`.
        allowable: The peak hinge stress that lasts `cycles` from a stress-free rest
            (`peak_for_life`), MPa.
        cycles: The life asked for.
    """

    workspace: StressLimitedWorkspace
    allowable: float
    cycles: float


def fatigue_limited_workspace(design: Design, cycles: float, load=None,
                              orientation=(0.0, 0.0, 0.0), hinge_curve: SNCurve | None = None,
                              **options) -> FatigueWorkspace:
    """The constant-orientation workspace (volume mm^3) whose every pose, reached from a
    stress-free rest and back, lasts `cycles`: the stress-limited workspace
    (`stress_limited_workspace`, its `options`) with the allowable replaced by the peak hinge
    stress of that life (`peak_for_life`). The rest at home under the load is not stress-free,
    so this is the workspace of a plane bending cycle from zero; `fatigue_life` of its boundary
    poses gives their lives from the real rest.

    Raises:
        ValueError: for a non-positive or non-finite `cycles`, or fewer than 1e3.
    """
    if not (np.isfinite(cycles) and cycles > 0):
        raise ValueError(f"cycles must be a positive, finite life, got {cycles}")
    hinge_curve = _curve("hinge", hinge_curve, design.hinge_material)
    allowable = peak_for_life(hinge_curve, cycles)
    load = reference.paper_load() if load is None else np.asarray(load, np.float64)
    ws = stress_limited_workspace(design, load, allowable, orientation, **options)
    return FatigueWorkspace(ws, allowable, float(cycles))
