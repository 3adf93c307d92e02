"""The optimisation's measures of a design: workspace, correction magnitude and the constraints.

Each measure is a differentiable scalar built from `mechanism` (this module computes no physics of
its own), under the paper's load, 27 N along -z at the platform centre:

- workspace: the stress-limited constant-orientation volume at zero orientation
  (`mechanism.analysis.workspace.stress_limited_workspace`), mm^3;
- correction: |compliant inverse - rigid IK| (the paper's "corrected values", every input) at the
  checking poses, at the fractions `Estimator.fractions` of each boundary ray of the design's own
  stress-limited workspace: its smooth maximum (a log-sum-exp, an upper bound of the maximum by
  at most `Estimator.temperature` * ln(count)), its exact maximum and its RMS, mm;
- constraints (`constraints`), each normalised so that <= 0 is feasible: the peak hinge stress at
  every checking pose at most the allowable, the smallest eigenvalue of the home stiffness and
  the home deflection no worse than structure (b)'s, the Jacobian's condition number bounded, the
  clearances, and `mechanism.design_margins` >= 0;
- optionally (`Estimator.micro`) the micro stage: the strut PZT extensions that put the loaded
  platform on each checking pose with the sliders at rigid IK (`micro_extensions`), the
  corrected values left for the micro stage to absorb, as a share of the PZT stroke
  (`Measures.micro_stroke`, <= 1: the micro stage absorbs every correction);
- optionally (`Estimator.clearances`) the parts' clearances (`mechanism.analysis.clearance`: limb to
  limb, limb to platform, limb to base, carriage to carriage) at the checking poses' equilibria
  and at home, their smooth minima (lower bounds, `Measures.clearance`), each constrained to at
  least its least gap (`Estimator.gaps`);
- optionally (`Estimator.dynamics`) the first natural frequency at the checking poses
  (`first_frequency_at`): the modes (`mechanism.compliant.modes.modes_at`) about the loaded
  equilibria of the compliant inverse solve already made for the correction, with
  `Estimator.payload_kg` at the platform centre, their smooth minimum over the poses and modes
  (`Measures.first_frequency`, Hz, a lower bound of the exact minimum by at most
  `FREQUENCY_TEMPERATURE_HZ` * ln(count)), and the constraint first_frequency >=
  `Limits.min_frequency`.

The allowable stress is the hinge's yield strength over `SAFETY_FACTOR`.
"""

import dataclasses
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import mechanism as mech
from mechanism import batching, clearance as mech_clearance, modes as mech_modes
from mechanism.analysis.fatigue import C17200_TF00, peak_for_life
from mechanism.analysis.workspace import stress_limited_workspace
from mechanism.compliant.linear_model import home_stiffness, min_eigenvalue  # noqa: F401 (its name here too)
from mechanism.core import smooth
from mechanism.design import (  # noqa: F401 (their names here too)
    SAFETY_FACTOR,
    allowable_stress,
    attachment_angles,
    strut_allowable,
)
from mechanism.geometry import neighbour_distances
from mechanism.kinematics import condition_one, stroke_share


LOAD_N = float(np.linalg.norm(mech.reference.paper_load()[:3]))
"""The paper's platform load's magnitude, N (27 N along -z, `mechanism.reference.paper_load`)."""

_LOAD_DIRECTION = mech.reference.paper_load() / LOAD_N
"""The paper's load per newton of `load_n`: the wrench [0, 0, -1, 0, 0, 0] (N, N mm)."""

PLATFORM_CLEARANCE_MM = 10.0
"""Least distance between neighbouring platform hinge points: a hinge clamp about 10 mm wide."""

BASE_CLEARANCE_MM = 25.0
"""Least distance between neighbouring slider stages on the base: a compact stage 25 mm wide."""

CONDITION_LIMIT = 100.0
"""Largest condition number of the rigid Jacobian (rotations scaled by the platform radius) at a
checking pose: a velocity amplification of 100 between the best and worst directions, against
about 10-30 for the paper's designs (their values are reported beside it)."""

FREQUENCY_TEMPERATURE_HZ = 0.5
"""Temperature of the smooth minimum of the natural frequencies (`first_frequency_at`), Hz. The
smooth minimum lies below the exact one by at most T ln(n), n = poses x `FREQUENCY_MODES`: 2.4 Hz
at the loop estimator (64 poses, n = 128), 3.5 Hz at the fine one (n = 1152), against a first
frequency of about 90 Hz at home with the paper's 2.752 kg payload and 495 Hz without (structure
(b)): at most 3-4 % and 0.5-0.7 %. That bound is reached only where every term is equal; terms a
few T above the minimum add nothing: T ln 2 = 0.35 Hz where only the lowest pair counts.
Measured at (b)'s loop checking poses: 0.35 Hz below the exact minimum of 432.5 Hz without a
payload, 0.62 Hz below 76.8 Hz with 2.752 kg (0.8 %). The bias is a lower bound, so the
constraint it enters errs on the safe side. In the normalised constraint
1 - f / `Limits.min_frequency` the minimum passes from one pose to another over T / limit, about
0.006 for an 80 Hz limit: as sharp as the loop's margin (`optimizer.Settings.margin`, 0.005),
where the correction's temperature, 1e-3 mm against corrections of about 0.02 mm, is 0.05."""

FREQUENCY_MODES = 2
"""Modes per pose in `first_frequency_at`: the lowest pair (equal at home for a three-fold design,
so both are needed for a derivative that is exact there, `mechanism.compliant.modes`). The third
lies far above (structure (b) at home: 803 Hz against 494, 539 Hz against 90 with the 2.752 kg
payload), where its weight in the smooth minimum, exp(-gap / T), is nil; the modal solve costs the
same for any count (one dense eigendecomposition per pose)."""


def load_wrench(load_n=LOAD_N):
    """The paper's load scaled to `load_n` N: the platform wrench [0, 0, -load_n N, 0, 0, 0]
    (N, N mm; jnp, traceable); `load_wrench()` is `mechanism.reference.paper_load()`."""
    return jnp.asarray(load_n, jnp.float64) * jnp.asarray(_LOAD_DIRECTION)


@dataclasses.dataclass(frozen=True)
class Estimator:
    """The sizes of the estimators (hashable: a static argument of jitted functions).

    Attributes:
        n_theta, n_phi: Rays of the workspace quadrature (n_theta * n_phi).
        n_samples, n_refine: Stress samples and regula-falsi steps per ray
            (`stress_limited_workspace`).
        fractions: Fractions of each stress-limited boundary ray at which the checking poses lie.
        temperature: Temperature of the log-sum-exp smooth maxima, mm (correction and
            extensions) and 1 (condition number, relative).
        micro: Also measure the micro stage's stroke (`Measures.micro_stroke`, one micro solve
            per checking pose: about a fifth more per evaluation).
        dynamics: Also measure the first natural frequency at the checking poses
            (`Measures.first_frequency`, one modal solve per checking pose about the equilibria
            already solved); its constraint needs `Limits.min_frequency`.
        payload_kg: The mass at the platform centre in those modes, kg (with `dynamics`). The
            equilibria are under the measures' load (27 N along -z by default, the weight of
            2.752 kg): set the two consistently.
        clearances: Also measure the clearances (`Measures.clearance`) at the checking poses
            and home, and constrain them (`constraints`).
        gaps: The least clearances, mm (`mechanism.analysis.clearance.Gaps`: 2 mm between limbs and
            from the platform by default).
        carriage: The carriages' size, mm (`mechanism.analysis.clearance.Carriage`, 25 x 25 x 10).
        reduced_modes: With `dynamics`: the first frequency of the platform-condensed problem
            (`mechanism.compliant.modes.reduced_frequencies`, a 6x6 eigenproblem per pose) instead
            of the full modal solve, lowered by `mechanism.compliant.modes.REDUCED_BOUND` (it is an
            upper bound, within 0.012 % of the full one with the paper's payload on (a), (b) and the
            committed designs: experiments/README.md, design_cost). Needs a payload: without
            one its error was measured at 1.3-11 %.
        modal_fractions: With `reduced_modes`: the fractions (of `fractions`) whose checking
            poses the first frequency and the pose stiffness are taken at, beside the active
            set's; None: all. Their minima lie at the workspace's edge (measured on (b): the
            certified worst poses at 0.96-1.0 of the boundary radius), and the exchange method
            carries each one's worst pose in the active set.
        modal_stride: With `modal_fractions`: every this many rays' poses of those fractions
            (1: every ray's).
        pose_stiffness: Also constrain the platform stiffness at every checking pose (the
            loaded `mechanism.stiffness_at`, rotations scaled by r (with `reduced_modes` the two
            smallest eigenvalues of the same condensation, `ReducedModes.scaled_stiffness`): the
            smooth minimum
            eigenvalue over the poses, `Limits.min_pose_stiffness`) and the peak strut stress
            (at most the strut's yield over `SAFETY_FACTOR`).
        active_poses: Slots of the exchange method's active set (`optimize.certification`):
            poses in region coordinates that `measures` checks beside the checking poses; 0:
            none.
        orientation_range: The claimed region's orientations, rad: every pose whose
            translation lies in the stress-limited workspace at zero orientation and whose
            angles lie within +-orientation_range each (`optimize.certification`); 0: zero
            orientation only.
        life_cycles: A fatigue life the claimed region must last, cycles (each pose reached
            from a stress-free rest and back); 0: none. The region is then the fatigue-limited
            workspace: the hinge allowable everywhere (the workspace, the stress constraint, the
            certificate) is the least of yield / 1.5 and the peak that lasts this life on
            C17200's S-N curve (`hinge_allowable`, `mechanism.analysis.fatigue.peak_for_life`:
            311 MPa at 1e9 cycles).
        capacity_factor: The payload multiple every checking pose must carry within the
            allowables (yield / 1.5, hinge and strut): the constraint "capacity", the peak
            stress ratio under capacity_factor x the load at the poses where the stage is
            positioned under it (one more inverse solve per pose); 0: none. Stability is not
            checked there: yield came first in every case measured (experiments/README.md,
            capacity).
    """

    n_theta: int = 4
    n_phi: int = 8
    n_samples: int = 4
    n_refine: int = 0
    fractions: tuple = (0.5, 0.9)
    temperature: float = 1e-3
    micro: bool = False
    dynamics: bool = False
    payload_kg: float = 0.0
    clearances: bool = False
    gaps: mech_clearance.Gaps = mech_clearance.Gaps()
    carriage: mech_clearance.Carriage = mech_clearance.Carriage()
    reduced_modes: bool = False
    modal_fractions: tuple | None = None
    modal_stride: int = 1
    pose_stiffness: bool = False
    active_poses: int = 0
    orientation_range: float = 0.0
    life_cycles: float = 0.0
    capacity_factor: float = 0.0

    def __post_init__(self):
        if not (self.life_cycles == 0 or (math.isfinite(self.life_cycles)
                                          and self.life_cycles >= 1e3)):
            raise ValueError(f"Estimator.life_cycles must be 0 (none) or a finite life >= 1e3 "
                             f"cycles, got {self.life_cycles!r}")
        if not (self.capacity_factor == 0 or (math.isfinite(self.capacity_factor)
                                              and self.capacity_factor > 0)):
            raise ValueError(f"Estimator.capacity_factor must be 0 (none) or a positive payload "
                             f"multiple, got {self.capacity_factor!r}")
        if self.reduced_modes and not (self.dynamics and self.payload_kg > 0):
            raise ValueError("Estimator.reduced_modes needs dynamics=True and a payload_kg > 0: "
                             "the reduced modal problem's error bound holds with a payload only")
        if self.modal_fractions is not None and not (
                self.reduced_modes and set(self.modal_fractions) <= set(self.fractions)):
            raise ValueError("Estimator.modal_fractions needs reduced_modes and must be some of "
                             f"the fractions {self.fractions}, got {self.modal_fractions!r}")
        if not (isinstance(self.modal_stride, int) and self.modal_stride >= 1):
            raise ValueError(f"Estimator.modal_stride must be an int >= 1, got "
                             f"{self.modal_stride!r}")
        if not (isinstance(self.active_poses, int) and self.active_poses >= 0):
            raise ValueError(f"Estimator.active_poses must be an int >= 0, got "
                             f"{self.active_poses!r}")
        if not (math.isfinite(self.orientation_range) and 0 <= self.orientation_range < 0.5):
            raise ValueError(f"Estimator.orientation_range must be in [0, 0.5) rad, got "
                             f"{self.orientation_range!r}")
        if not (math.isfinite(self.payload_kg) and self.payload_kg >= 0):
            raise ValueError(f"Estimator.payload_kg must be finite and >= 0 (kg), got "
                             f"{self.payload_kg!r}")
        for name, value in (*self.gaps._asdict().items(), *self.carriage._asdict().items()):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"Estimator gap or carriage size {name} must be finite and >= 0 "
                                 f"(mm), got {value!r}")

    @property
    def rays(self) -> int:
        return self.n_theta * self.n_phi

    @property
    def checking_poses(self) -> int:
        return self.rays * len(self.fractions)


LOOP = Estimator()
"""The optimisation loop's cheap estimator: 32 rays, 4 stress samples each, 64 checking poses."""

FINE = Estimator(n_theta=12, n_phi=24, n_samples=12, n_refine=3)
"""The reporting estimator: 288 rays, 12 samples and 3 refinements each, 576 checking poses."""

GRAVITY = 9.81
"""m/s^2: the weight of a payload (`PAYLOAD_KG`)."""

PAYLOAD_KG = LOAD_N / GRAVITY
"""The paper's 27 N read as a payload's mass, 2.752 kg: its weight is the measures' load."""

BUILDABLE = Estimator(clearances=True, dynamics=True, payload_kg=PAYLOAD_KG, reduced_modes=True,
                      modal_fractions=(0.9,), modal_stride=2, pose_stiffness=True,
                      active_poses=8)
"""The loop estimator with every constraint of a buildable design: the clearances, the first
frequency with the paper's payload (by the reduced modal problem, at the outer checking poses of
every other ray and the active set), the platform stiffness (there too) and the strut stress at
every checking pose, and 8 slots of worst poses carried between outer iterations (the exchange method, `optimize.certification`).
Its limits: (b)'s certified ones (`optimize.certification.certified_limits`)."""

BUILDABLE_FINE = dataclasses.replace(FINE, clearances=True, dynamics=True, payload_kg=PAYLOAD_KG,
                                     pose_stiffness=True)
"""The fine estimator with the same constraints and the full modal solve (576 per evaluation)."""

STIFFNESS_TEMPERATURE = 0.5
"""N/mm: the smooth minimum of the scaled platform stiffness eigenvalues over the poses
(`Estimator.pose_stiffness`), below the exact one by at most 0.5 ln(6 n) N/mm (3 N/mm at 76
poses, 0.6 % of (b)'s 466): conservative."""


def hinge_allowable(design, estimator: Estimator):
    """The hinge allowable of an estimator's problem, MPa: yield / `SAFETY_FACTOR`, or with
    `Estimator.life_cycles` the least of that and the peak of a cycle from a stress-free rest
    that lasts the life on C17200's S-N curve (the toolkit's hinge material)."""
    static = allowable_stress(design)
    if not estimator.life_cycles:
        return static
    return jnp.minimum(static, peak_for_life(C17200_TF00, estimator.life_cycles))


class Measures(NamedTuple):
    """A design's measures (see the module docstring); units mm, mm^3, MPa, N/mm.

    Attributes:
        workspace: Stress-limited workspace volume, mm^3.
        kinematic_workspace: Its kinematic volume on the same rays, mm^3.
        smooth_max_correction: Log-sum-exp of |correction| over the checking poses and inputs, mm.
        max_correction: Max |correction|, mm.
        rms_correction: RMS correction, mm.
        max_hinge_stress: Peak hinge von Mises stress over the checking poses and home, MPa.
        min_stiffness: Smallest eigenvalue of the home stiffness (rotations scaled by the platform
            radius r: rotation columns and rows divided by r), N/mm. The stiffness is that of the
            straight limbs at home (`linear_model.linear_system`), which is the exact tangent
            of the unloaded mechanism there. Measured against `stiffness_at` the loaded home
            equilibrium (27 N): the smallest eigenvalue 0.18 % higher for (a) and (b) and
            0.04-0.05 % for the chosen designs of experiments/README.md (the load's geometric
            stiffness), so the comparison with (b)'s is unchanged.
        home_deflection: |platform centre displacement| at home under the load, by that
            stiffness (linear), mm; within 1e-5 relative of the nonlinear forward solve's.
        max_condition: Smooth maximum of the Jacobian's condition number over the checking poses.
        platform_clearance: Least distance between neighbouring platform points, mm.
        base_clearance: Least distance between neighbouring base points, mm.
        margins: `design_margins` flattened, each in its own unit (mm, rad, MPa).
        converged: Every compliant solve converged.
        result: Their combined solver result bits (`mechanism.Result`).
        micro_stroke: With `Estimator.micro`: the smooth maximum over the checking poses and
            struts of |e - e_mid| / (half the PZT stroke), e the extensions `micro_extensions`
            and e_mid the stroke's middle (dimensionless, <= 1 where every extension is inside
            the stroke, an upper bound of the exact share); None otherwise.
        first_frequency: With `Estimator.dynamics`: the smooth minimum (`first_frequency_at`)
            over the checking poses and their lowest modes of the natural frequencies, Hz (a
            lower bound of the exact minimum); None otherwise.
        max_strut_stress: With `Estimator.pose_stiffness`: the peak strut von Mises stress over
            the poses, MPa.
        pose_stiffness: With `Estimator.pose_stiffness`: the smooth minimum over the poses of
            the loaded platform stiffness's eigenvalues (rotations scaled by r), N/mm.
        reduced_share: With `Estimator.reduced_modes`: the largest limb share of the reduced
            first mode's energy over the poses (a diagnostic).
        capacity_stress: With `Estimator.capacity_factor`: the peak hinge or strut stress over
            its allowable (yield / 1.5) at the poses where the stage is positioned under that
            multiple of the load (`capacity_ratio`); None otherwise.
        clearance: With `Estimator.clearances`: each clearance of
            `mechanism.analysis.clearance.Clearances` (in its order, `CLEARANCE_CONSTRAINTS`), its
            smooth minimum over the checking poses' equilibria and home (the straight limbs), mm
            (`clearance_at`); None otherwise.
    """

    workspace: jax.Array
    kinematic_workspace: jax.Array
    smooth_max_correction: jax.Array
    max_correction: jax.Array
    rms_correction: jax.Array
    max_hinge_stress: jax.Array
    min_stiffness: jax.Array
    home_deflection: jax.Array
    max_condition: jax.Array
    platform_clearance: jax.Array
    base_clearance: jax.Array
    margins: jax.Array
    converged: jax.Array
    result: jax.Array
    micro_stroke: jax.Array | None = None
    first_frequency: jax.Array | None = None
    clearance: jax.Array | None = None
    max_strut_stress: jax.Array | None = None
    pose_stiffness: jax.Array | None = None
    reduced_share: jax.Array | None = None
    capacity_stress: jax.Array | None = None


def scaled_stiffness_eigenvalues(design, k):
    """The eigenvalues (..., 6) of platform stiffnesses k (..., 6, 6) with rotations scaled by
    the platform radius r (N/mm), ascending, by Jacobi rotations (no LAPACK: batches under vmap)
    with first-order derivatives v^T dK v (a symmetric function of them, such as a smooth
    minimum, has an exact derivative at a repeated pair)."""
    scale = jnp.concatenate([jnp.ones(3), jnp.full(3, 1.0 / design.platform_radius)])
    k = k * scale[:, None] * scale[None, :]
    flat = jnp.reshape(k, (-1, 6, 6))

    return jnp.reshape(jax.vmap(mech.linalg.symmetric_eigenvalues)(flat), jnp.shape(k)[:-1])


def region_poses(design, coordinates, load, estimator):
    """Poses (n, 6) [mm, rad] of region coordinates (n, 7): a unit direction d (3), a fraction
    s of the stress-limited boundary's radius R(d) along it (`mechanism.analysis.workspace.
    stress_limited_radii` at the estimator's samples) and the angles (3), rad: [s R(d) d, angles].
    Returns (poses, converged, result bits); differentiable in the design through R."""
    d = coordinates[:, :3] / jnp.linalg.norm(coordinates[:, :3], axis=1, keepdims=True)
    radii, _, ok, bits = mech.workspace.stress_limited_radii(
        design, load, hinge_allowable(design, estimator), d, n_samples=estimator.n_samples,
        n_refine=estimator.n_refine)
    return jnp.concatenate([coordinates[:, 3:4] * radii[:, None] * d, coordinates[:, 4:]],
                           axis=1), ok, bits


def home_coordinates(n: int) -> np.ndarray:
    """n region coordinates of home (direction +z, fraction 0, zero angles): an empty active
    set's slots (home is checked anyway)."""
    return np.tile(np.array([0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]), (n, 1))


def smooth_max(x, temperature):
    """temperature * log(sum(exp(x / temperature))): >= max(x), by at most temperature * ln(n)
    (`mechanism.core.smooth.smooth_max` over every entry)."""
    return smooth.smooth_max(x, temperature)


def _flat_margins(design):
    return jnp.concatenate([jnp.ravel(m) for m in mech.design_margins(design).values()])


def margin_names(design) -> list:
    """The label of each entry of `Measures.margins`."""
    out = []
    for name, m in mech.design_margins(design, np).items():
        size = int(np.size(m))
        out += [name] if size == 1 else [f"{name}[{i}]" for i in range(size)]
    return out


def micro_extensions(design, poses, load):
    """The strut PZT extensions (mm, (n, 6)) that put the loaded platform on each pose (n, 6)
    with the sliders at rigid IK, what the micro stage absorbs when the macro stage ignores the
    compliance (`mechanism.solve_micro`), and whether each solve converged (n,)."""
    eq = mech.solve_micro(design, poses, mech.rigid_ik(design, poses)[0], load)
    return eq.extensions, eq.converged


def micro_stroke_at(design, poses, load, temperature=LOOP.temperature):
    """`Measures.micro_stroke` at given poses (n, 6): the smooth maximum (log-sum-exp,
    `temperature` in mm of extension) of `stroke_share` of `micro_extensions` over the poses and
    struts, dimensionless; and whether every micro solve converged."""
    extensions, converged = micro_extensions(design, poses, load)
    half = 0.5 * (design.extension_max - design.extension_min)     # mm
    share = jnp.sqrt(stroke_share(design, extensions) ** 2 + (1e-6 / half) ** 2)
    return smooth_max(share, temperature / half), jnp.all(converged)


def first_frequency_at(design, poses, load, payload_kg=0.0,
                       temperature=FREQUENCY_TEMPERATURE_HZ, eq=None, reduced=False):
    """`Measures.first_frequency` at given poses (n, 6): the smooth minimum
    (`mechanism.compliant.modes.smooth_min`, `temperature` in Hz) over the poses and their
    `FREQUENCY_MODES` lowest modes of the natural frequencies (`mechanism.compliant.modes.modes_at`)
    about the compliant inverse equilibria at the poses under `load`, with `payload_kg` at the
    platform centre (its weight is not added: `load` carries it), Hz; and whether every solve
    converged (the equilibrium and finite frequencies). A lower bound of the exact minimum, by at
    most `temperature` * ln(n * FREQUENCY_MODES); an unstable equilibrium gives a negative frequency
    (`mechanism.compliant.modes`). Differentiable in the design, the poses, the load and the
    payload.

    Args:
        design: The mechanism (materials with densities).
        poses: (n, 6) platform poses [mm, rad]; unused where `eq` is given.
        load: The platform wrench [N, N*mm]; unused where `eq` is given.
        payload_kg: The point mass at the platform centre, kg.
        temperature: The smooth minimum's temperature, Hz (`FREQUENCY_TEMPERATURE_HZ`).
        eq: The inverse equilibria at the poses under the load, already solved
            (`mechanism.solve_inverse`; `measures` passes the checking poses'); solved here
            where None.
        reduced: The platform-condensed problem (`mechanism.compliant.modes.reduced_frequencies`),
            lowered by `mechanism.compliant.modes.REDUCED_BOUND`, from the closed-form tangents;
            then also returns the largest limb share of the first mode's energy and the condensed
            platform stiffnesses (n, 6, 6) (third and fourth values).
    """
    if eq is None:
        eq = mech.solve_inverse(design, poses, load)
    if reduced:
        r = mech_modes.reduced_frequencies(design, eq, payload_kg, n_modes=FREQUENCY_MODES)
        f = (1.0 - mech_modes.REDUCED_BOUND) * r.frequencies_hz
        return (mech_modes.smooth_min(jnp.ravel(f), temperature), jnp.all(r.converged),
                jnp.max(r.limb_share), r.scaled_stiffness)
    frequencies, converged = _lowest_frequencies(design, eq, payload_kg)
    return mech_modes.smooth_min(jnp.ravel(frequencies), temperature), jnp.all(converged)


def clearance_at(design, eq, estimator: Estimator = LOOP):
    """`Measures.clearance`: the smooth minima (`mechanism.analysis.clearance.smooth_clearances`)
    of the clearances at the equilibria `eq` (a batch) and at home (the straight limbs, the unloaded
    equilibrium), (6,) mm in `mechanism.analysis.clearance.FIELDS` order; differentiable."""
    nodes = mech_clearance.limb_nodes(design, eq)
    home = mech_clearance.rigid_limb_nodes(design, jnp.zeros(6))
    centre, rotation = mech_clearance.pose_frame(design, jnp.zeros(6))
    c = mech_clearance.smooth_clearances(
        design, jnp.concatenate([nodes, home[None]]),
        jnp.concatenate([eq.centre, centre[None]]),
        jnp.concatenate([eq.rotation, rotation[None]]), estimator.carriage)
    return jnp.stack(c)


def _lowest_frequencies(design, eq, payload_kg):
    """The `FREQUENCY_MODES` lowest frequencies (n, FREQUENCY_MODES), Hz, and whether each
    modal solve converged (n,), at a batch of n equilibria (`mechanism.compliant.modes.modes_at`,
    which runs one pose per chunk: see `mechanism.compliant.modes._MODES` on CPU LAPACK under
    vmap)."""
    m = mech_modes.modes_at(design, eq, payload_kg, n_modes=FREQUENCY_MODES)
    return m.frequencies_hz, m.converged


def checking_poses(ws, estimator: Estimator = LOOP):
    """The checking poses (rays x fractions, 6) [mm, rad] at zero orientation: the fractions
    `estimator.fractions` of each ray of a stress-limited workspace `ws`
    (`stress_limited_workspace` at the estimator's sizes)."""
    fractions = jnp.asarray(estimator.fractions)
    points = (fractions[:, None, None] * ws.radii[None, :, None]) * ws.directions[None]
    return jnp.concatenate([points, jnp.zeros_like(points)], axis=-1).reshape(-1, 6)


def design_checking_poses(design, estimator: Estimator = LOOP, load_n=LOAD_N) -> np.ndarray:
    """`checking_poses` of `design`'s own stress-limited workspace under `load_n` N (compiled
    once per estimator): the poses `measures` checks, for host-side studies."""
    return np.asarray(_checking_jit(design, estimator, jnp.asarray(load_n, jnp.float64)))


def _design_checking(design, estimator, load_n):
    ws = stress_limited_workspace(design, load_wrench(load_n), hinge_allowable(design, estimator),
                                  n_theta=estimator.n_theta, n_phi=estimator.n_phi,
                                  n_samples=estimator.n_samples, n_refine=estimator.n_refine)
    return checking_poses(ws, estimator)


_checking_jit = batching.jit(_design_checking, static_argnames=("estimator",))


def measures(design, estimator: Estimator = LOOP, load_n=LOAD_N, active=None) -> Measures:
    """Every measure of `design` with `estimator` under `load_n` N along -z (see `Measures`).

    `active`: the exchange method's active set, (estimator.active_poses, 7) region coordinates
    (`region_poses`; home where None): its poses enter every pose-dependent constraint (stresses,
    conditioning, clearances, frequency, stiffness) beside the checking poses, not the
    correction. Differentiable in the design (jit, grad); where a compliant solve did not
    converge, `converged` is False and the derivatives of what depends on it are zero."""
    load = load_wrench(load_n)
    allowable = hinge_allowable(design, estimator)
    ws = stress_limited_workspace(design, load, allowable, n_theta=estimator.n_theta,
                                  n_phi=estimator.n_phi, n_samples=estimator.n_samples,
                                  n_refine=estimator.n_refine)
    poses = checking_poses(ws, estimator)
    n_check = poses.shape[0]
    converged = ws.converged
    bits = jnp.asarray(ws.result)
    eq = mech.solve_inverse(design, poses, load)
    if estimator.active_poses:
        if active is None:
            active = home_coordinates(estimator.active_poses)
        active = jnp.asarray(active, jnp.float64)
        if active.shape != (estimator.active_poses, 7):
            raise ValueError(f"active must be ({estimator.active_poses}, 7) region coordinates, "
                             f"got shape {active.shape}")
        extra, ok, extra_bits = region_poses(design, active, load, estimator)
        # solved apart: with the checking poses they would pad to a batch bucket 4 x larger
        eq_extra = mech.solve_inverse(design, extra, load)
        eq = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), eq, eq_extra)
        poses = jnp.concatenate([poses, extra])
        converged, bits = converged & ok, bits | extra_bits
    corrected = eq.corrected[:n_check]
    correction = jnp.sqrt(corrected**2 + 1e-12)             # |c| smooth at 0 (1e-6 mm)
    stress = jnp.max(eq.hinge_stress)
    stiffness, deflection = home_stiffness(design, load)
    condition = jax.vmap(lambda p: condition_one(design, p, design.platform_radius))(poses)
    t = attachment_angles(design.alpha)
    converged = converged & jnp.all(eq.converged)
    bits = bits | jnp.max(eq.result & 7)
    micro = None
    if estimator.micro:
        micro, micro_ok = micro_stroke_at(design, poses, load, estimator.temperature)
        converged = converged & micro_ok
    frequency = share = scaled_k = None
    if estimator.dynamics:
        modal_eq = eq
        if estimator.modal_fractions is not None:
            keep = np.concatenate([
                k * estimator.rays + np.arange(0, estimator.rays, estimator.modal_stride)
                for k, f in enumerate(estimator.fractions) if f in estimator.modal_fractions]
                + [np.arange(n_check, poses.shape[0])])
            modal_eq = jax.tree_util.tree_map(lambda a: a[keep], eq)
        out = first_frequency_at(design, None, load, estimator.payload_kg, eq=modal_eq,
                                 reduced=estimator.reduced_modes)
        frequency, modes_ok = out[:2]
        if estimator.reduced_modes:
            share, scaled_k = out[2:]
        converged = converged & modes_ok
    clearance = clearance_at(design, eq, estimator) if estimator.clearances else None
    strut = pose_k = None
    if estimator.pose_stiffness:
        strut = jnp.max(eq.strut_stress)
        if scaled_k is None:                 # else the reduced modes' condensation's
            scaled_k = scaled_stiffness_eigenvalues(design, mech.stiffness_at(design, eq))
        pose_k = mech_modes.smooth_min(jnp.ravel(scaled_k), STIFFNESS_TEMPERATURE)
    capacity = None
    if estimator.capacity_factor:
        ratio, capacity_ok = capacity_ratio(design, poses, estimator.capacity_factor * load)
        capacity, converged = jnp.max(ratio), converged & jnp.all(capacity_ok)
    return Measures(
        workspace=ws.volume,
        kinematic_workspace=ws.kinematic_volume,
        smooth_max_correction=smooth_max(correction, estimator.temperature),
        max_correction=jnp.max(correction),
        rms_correction=jnp.sqrt(jnp.mean(corrected**2)),
        max_hinge_stress=jnp.maximum(stress, ws.home_stress),
        min_stiffness=stiffness,
        home_deflection=deflection,
        max_condition=smooth_max(condition, 1.0),
        platform_clearance=jnp.min(neighbour_distances(design.platform_radius,
                                                       t + design.platform_offsets)),
        base_clearance=jnp.min(neighbour_distances(design.base_radius, t)),
        margins=_flat_margins(design),
        converged=converged,
        result=bits,
        micro_stroke=micro,
        first_frequency=frequency,
        clearance=clearance,
        max_strut_stress=strut,
        pose_stiffness=pose_k,
        reduced_share=share,
        capacity_stress=capacity,
    )


def capacity_ratio(design, poses, load):
    """The peak hinge or strut stress over its allowable (yield / 1.5) where the stage is
    positioned at `poses` (n, 6) under `load` (a multiple of the payload), per pose (n,), and
    whether each solve converged (n,)."""
    eq = mech.solve_inverse(design, poses, load)
    ratio = jnp.maximum(jnp.max(eq.hinge_stress, axis=(-2, -1)) / allowable_stress(design),
                        jnp.max(eq.strut_stress, axis=-1) / strut_allowable(design))
    return ratio, eq.converged


class Limits(NamedTuple):
    """The constraints' reference values (float64 scalars).

    Attributes:
        allowable: Allowable hinge stress, MPa.
        min_stiffness: Least allowed smallest scaled stiffness eigenvalue, N/mm (structure (b)'s).
        max_deflection: Largest allowed home deflection, mm (structure (b)'s).
        max_condition: Largest allowed condition number (`CONDITION_LIMIT`).
        min_frequency: Least allowed first natural frequency, Hz, for `Estimator.dynamics`
            (`Measures.first_frequency`); NaN (the default): none set, and `constraints` of
            measures with a first frequency raises (choose it for the payload the estimator
            carries).
        min_pose_stiffness: Least allowed smallest scaled platform stiffness eigenvalue at any
            pose, N/mm, for `Estimator.pose_stiffness` (`Measures.pose_stiffness`); NaN: none
            set (then `constraints` raises).
    """

    allowable: float
    min_stiffness: float
    max_deflection: float
    max_condition: float = CONDITION_LIMIT
    min_frequency: float = math.nan
    min_pose_stiffness: float = math.nan


CONSTRAINTS = ("stress", "stiffness", "deflection", "condition", "platform_clearance",
               "base_clearance")
"""The names of `constraints`' first entries; the margins of `design_margins` follow."""

CLEARANCE_CONSTRAINTS = tuple(f"clearance_{name}" for name in mech_clearance.FIELDS)
"""The names of the clearance constraints (`Estimator.clearances`), after the first frequency's."""

CLEARANCE_SCALE_MM = mech_clearance.LIMB_GAP_MM
"""The clearance constraints' unit: (least gap - clearance) / 2 mm."""


def constraints(m: Measures, limits: Limits, gaps=mech_clearance.Gaps(), strut_limit=None):
    """The constraint values, feasible where <= 0, dimensionless: (len(CONSTRAINTS) + margins,).

    stress: max stress / allowable - 1; stiffness: 1 - min eigenvalue / (b)'s; deflection:
    deflection / (b)'s - 1; condition: smooth max / limit - 1; clearances: 1 - distance / least
    distance; margins: -margin (in its own unit); then, where measured, micro_stroke: the share
    of the PZT stroke - 1; first_frequency: 1 - first frequency / `Limits.min_frequency` (which
    must then be set: ValueError where it is NaN or not positive); the clearances (`Measures.
    clearance`): (least gap - clearance) / `CLEARANCE_SCALE_MM`, each (`CLEARANCE_CONSTRAINTS`),
    the least gaps `gaps` (`Estimator.gaps`); with the pose stiffness: strut_stress: peak /
    `strut_limit` (MPa, `strut_allowable`) - 1 and pose_stiffness: 1 - smooth min /
    `Limits.min_pose_stiffness`; with `Estimator.capacity_factor`: capacity: the stress ratio
    under that multiple of the load - 1."""
    if m.pose_stiffness is not None and strut_limit is None:
        raise ValueError("constraints of measures with the pose stiffness need strut_limit, "
                         "MPa (`strut_allowable(design)`)")
    extra = [] if m.micro_stroke is None else [jnp.reshape(m.micro_stroke - 1.0, (1,))]
    if m.first_frequency is not None:
        least = limits.min_frequency
        if not batching.is_traced(least) and not (np.isfinite(least) and float(least) > 0.0):
            raise ValueError("the measures carry a first frequency (Estimator.dynamics) but "
                             f"Limits.min_frequency is {least!r}: set it to the least allowed "
                             "first natural frequency, Hz (> 0)")
        extra.append(jnp.reshape(1.0 - m.first_frequency / least, (1,)))
    if m.clearance is not None:
        extra.append((jnp.asarray(gaps) - m.clearance) / CLEARANCE_SCALE_MM)
    if m.pose_stiffness is not None:
        least = limits.min_pose_stiffness
        if not batching.is_traced(least) and not (np.isfinite(least) and float(least) > 0.0):
            raise ValueError("the measures carry the platform stiffness at every pose "
                             "(Estimator.pose_stiffness) but Limits.min_pose_stiffness is "
                             f"{least!r}: set it, N/mm (> 0)")
        extra.append(jnp.stack([m.max_strut_stress / strut_limit - 1.0,
                                1.0 - m.pose_stiffness / least]))
    if m.capacity_stress is not None:
        extra.append(jnp.reshape(m.capacity_stress - 1.0, (1,)))
    return jnp.concatenate([jnp.stack([
        m.max_hinge_stress / limits.allowable - 1.0,
        1.0 - m.min_stiffness / limits.min_stiffness,
        m.home_deflection / limits.max_deflection - 1.0,
        m.max_condition / limits.max_condition - 1.0,
        1.0 - m.platform_clearance / PLATFORM_CLEARANCE_MM,
        1.0 - m.base_clearance / BASE_CLEARANCE_MM,
    ]), -m.margins, *extra])


def reference_limits(load_n=LOAD_N, estimator: Estimator | None = None) -> Limits:
    """The limits from structure (b) (`mechanism.paper_design("b")`): its scaled stiffness
    eigenvalue and its home deflection under `load_n` N (neither depends on an estimator); with
    an `estimator` that measures the dynamics, also the least first frequency: (b)'s own
    (`Measures.first_frequency` at that estimator, the smooth minimum over its checking poses
    with the estimator's payload), so that a design must resonate no lower than (b); likewise
    the platform stiffness over the poses (`Estimator.pose_stiffness`); the allowable is the
    estimator's (`hinge_allowable`: with a fatigue life, its peak). Over (b)'s whole region
    instead of its checking poses: `optimize.certification.certified_limits`."""
    b = mech.paper_design("b")
    stiffness, deflection = _home_stiffness_jit(b, load_wrench(load_n))
    allowable = allowable_stress(b) if estimator is None else hinge_allowable(b, estimator)
    limits = Limits(float(allowable), float(stiffness), float(deflection))
    if estimator is not None and (estimator.dynamics or estimator.pose_stiffness):
        m = evaluate(b, estimator, load_n)
        if estimator.dynamics:
            limits = limits._replace(min_frequency=float(m.first_frequency))
        if estimator.pose_stiffness:
            limits = limits._replace(min_pose_stiffness=float(m.pose_stiffness))
    return limits


_measures_jit = batching.jit(measures, static_argnames=("estimator",))
_home_stiffness_jit = batching.jit(home_stiffness)


def evaluate(design, estimator: Estimator = LOOP, load_n=LOAD_N, active=None) -> Measures:
    """`measures` compiled (one program per estimator), on concrete designs."""
    if estimator.active_poses and active is None:
        active = home_coordinates(estimator.active_poses)
    return _measures_jit(design, estimator, jnp.asarray(load_n, jnp.float64), active)


def constraint_names(design, estimator: Estimator = LOOP) -> list:
    """The label of each entry of `constraints` for measures at `estimator` (`CONSTRAINTS`, the
    margins, then "micro_stroke", "first_frequency" and `CLEARANCE_CONSTRAINTS` where
    measured)."""
    return (list(CONSTRAINTS) + margin_names(design)
            + (["micro_stroke"] if estimator.micro else [])
            + (["first_frequency"] if estimator.dynamics else [])
            + (list(CLEARANCE_CONSTRAINTS) if estimator.clearances else [])
            + (["strut_stress", "pose_stiffness"] if estimator.pose_stiffness else [])
            + (["capacity"] if estimator.capacity_factor else []))


ACTIVE_TOL = 0.01
"""A constraint is active (`report`'s "active_constraints") where its normalised value lies
within 0.01 of its limit (1 % of a stress or frequency limit, 0.02 mm of a clearance)."""

FEASIBLE_TOL = 1e-9
"""A design is feasible where every normalised constraint is <= this: (a) and (b) sit exactly on
the stiffness and deflection limits, which are (b)'s own (and (a)'s are equal: with the sliders
held the slider directions do not enter), so round-off must not decide."""


def report(design, limits: Limits, estimator: Estimator = FINE, load_n=LOAD_N) -> dict:
    """A design's measures (`evaluate`) as a flat dict with units in the keys, the worst of its
    constraints but eps (`constraints`, normalised: <= 0 is met) and whether it is feasible
    (every one <= `FEASIBLE_TOL`, every solve converged): what the experiments and notebooks
    compare designs by. At the fine estimator by default.

    Returns:
        {"workspace_mm3", "max_correction_mm", "rms_correction_mm", "max_hinge_stress_MPa",
        "min_stiffness" (N/mm), "home_deflection_mm", "max_condition", "kinematic_workspace_mm3",
        "worst_constraint", "feasible"}, and "first_frequency_Hz" where the estimator measures
        it (`Estimator.dynamics`), "clearance_<name>_mm" for each of
        `mechanism.analysis.clearance.FIELDS` where it measures them (`Estimator.clearances`), and
        "active_constraints": the names (`constraint_names`) of those within `ACTIVE_TOL` of
        their limits.
    """
    m = evaluate(design, estimator, load_n)
    g = np.asarray(constraints(m, limits, estimator.gaps, strut_allowable(design)))
    optional = ({} if m.first_frequency is None
                else {"first_frequency_Hz": float(m.first_frequency)})
    if m.clearance is not None:
        optional.update({f"clearance_{name}_mm": float(c)
                         for name, c in zip(mech_clearance.FIELDS, m.clearance, strict=True)})
    names = constraint_names(design, estimator)
    optional["active_constraints"] = [n for n, v in zip(names, g, strict=True) if v > -ACTIVE_TOL]
    return {"workspace_mm3": float(m.workspace), "max_correction_mm": float(m.max_correction),
            "rms_correction_mm": float(m.rms_correction),
            "max_hinge_stress_MPa": float(m.max_hinge_stress),
            "min_stiffness": float(m.min_stiffness), "home_deflection_mm": float(m.home_deflection),
            "max_condition": float(m.max_condition),
            "kinematic_workspace_mm3": float(m.kinematic_workspace),
            "worst_constraint": float(np.max(g)),
            "feasible": bool(m.converged) and bool(np.all(g <= FEASIBLE_TOL)), **optional}


def paper_pose_corrections(design, load_n=LOAD_N):
    """|corrected values| (mm, (6, 6)) at the paper's six Table II poses under the load."""
    poses = mech.pose_from_degrees([row["pose"] for row in mech.reference.paper_tables()["table2"]])
    eq = mech.solve_inverse(design, poses, load_wrench(load_n))
    return np.abs(np.asarray(eq.corrected)), np.asarray(eq.converged)



