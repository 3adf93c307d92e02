"""Manufacturing tolerances and the as-built pose error they leave: first order and Monte Carlo.

A machine built to the drawing is commanded with the nominal model's compliant inputs (the
inverse under the load at each target pose); its parts differ from the drawing by deviations
drawn uniformly within their tolerances (`Tolerances`: every part inspected and inside its
band, nothing known of the process; a standard deviation of tol / sqrt(3)), independently:
- geometric (66 per machine): each base point B_i and each platform point M_i per axis, each
  hinge's and strut's length, each slider's direction (its in-plane angle and its tilt);
- compliance (3): the hinges' radius and the two Young's moduli (hinge, strut), common to the
  machine (the `Design` carries one hinge section and one modulus per material: a per-hinge
  scatter of the radius would need per-limb sections).

The pose error is split in two, each exact in its own model: the geometric deviations move the
rigid loop closure |B_i + q_i a_i - c - R M_i| = L_i at the inputs (`geometric_errors`); the
compliance deviations move the compliant forward solve at those inputs (`compliance_errors`).
Their sum leaves out the cross terms, the change of the load's deflection by the geometric
deviations: of order (0.01 mm / 100 mm) x (the deflection), under a nanometre here.

Errors are [dx, dy, dz] mm and the rotation vector of R_built R_target^T, rad (not Euler angles).
`error_budget` propagates the covariance to first order (sensitivities by implicit
differentiation) and `monte_carlo` draws machines and solves both models for each.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import geometry
from ..compliant.equilibrium import solve_forward, solve_inverse
from ..core import batching
from ..core.rotation import euler_to_matrix, log_so3
from ..core.units import DEG
from ..design import N_LIMBS, Design, with_errors, with_leaves
from ..kinematics import ik_one


class Tolerances(NamedTuple):
    """Half widths of the tolerance bands (+-), in mm, rad and relative units."""

    hinge_radius: float = 0.005
    hinge_length: float = 0.02
    strut_length: float = 0.02
    attachment: float = 0.01
    slider_direction: float = 0.05 * DEG
    youngs_modulus: float = 0.02


REASONS = {
    "hinge_radius": "mm: a 1.8 mm diameter turned or cylindrically ground to IT5 (+-0.0045 mm "
                    "for 1-3 mm, ISO 286-1); wire EDM holds about the same",
    "hinge_length": "mm: a shoulder position on a CNC lathe (ISO 2768-f gives +-0.05 mm; "
                    "+-0.02 with the shoulders ground)",
    "strut_length": "mm: a faced length between the hinge shoulders, as the hinge length",
    "attachment": "mm per axis: jig-bored or CMM-measured hole positions on the base plate and the "
                  "platform (+-0.01 mm, a jig borer's positioning)",
    "slider_direction": "rad per angle: a profile rail aligned against a reference edge, 5 um "
                        "over 6 mm (0.05 deg), in-plane and in tilt",
    "youngs_modulus": "relative: the scatter of E within a grade and temper (beryllium bronze "
                      "C17200 125-130 GPa; aluminium 2024 72-74 GPa): +-2 %",
}
"""Why each default (`Tolerances`)."""


def check_tolerances(tolerances: Tolerances) -> Tolerances:
    """Raises ValueError naming each entry that is negative or not finite; returns it."""
    bad = [f"{name} = {value!r}" for name, value in tolerances._asdict().items()
           if not (np.isfinite(value) and value >= 0)]
    if bad:
        raise ValueError("tolerances must be finite and >= 0: " + ", ".join(bad))
    return tolerances


GROUPS = {"base_points": 18, "platform_points": 18, "hinge_lengths": 12, "strut_lengths": 6,
          "slider_directions": 12, "hinge_radius": 1, "hinge_modulus": 1, "strut_modulus": 1}
"""The deviations of one machine, in order (their count): base points (6, 3) and platform points
(6, 3) mm, the hinges' lengths (6, 2: base, platform) and the struts' (6,) mm, the sliders'
in-plane angles and tilts (6, 2) rad, the hinge radius mm and the moduli (relative)."""

N_GEOMETRIC = 66


def half_widths(tolerances: Tolerances = Tolerances()) -> np.ndarray:
    """Each deviation's tolerance (+-), `GROUPS` order, (69,)."""
    t = check_tolerances(tolerances)
    per = {"base_points": t.attachment, "platform_points": t.attachment,
           "hinge_lengths": t.hinge_length, "strut_lengths": t.strut_length,
           "slider_directions": t.slider_direction, "hinge_radius": t.hinge_radius,
           "hinge_modulus": t.youngs_modulus, "strut_modulus": t.youngs_modulus}
    return np.concatenate([np.full(n, per[name]) for name, n in GROUPS.items()])


def _split(g):
    base, plat, hinges, struts, angles = jnp.split(g, np.cumsum([18, 18, 12, 6]))
    return (base.reshape(6, 3), plat.reshape(6, 3), hinges.reshape(6, 2), struts,
            angles.reshape(6, 2))


def _frame(design, pose):
    centre = jnp.stack([pose[0], pose[1], geometry.home_height(design) + pose[2]])
    return centre, euler_to_matrix(pose[3:])


def closure(design: Design, inputs, pose, g):
    """The rigid loop closures |B_i + q_i a_i - c - R M_i| - L_i (6,) mm of the machine with
    geometric deviations g (66,) at slider inputs (6,) mm and a pose."""
    base, plat, hinges, struts, angles = _split(g)
    phi = design.slider_angles + angles[:, 0]
    tau = design.slider_tilts + angles[:, 1]
    a = jnp.stack([jnp.cos(phi) * jnp.cos(tau), jnp.sin(phi) * jnp.cos(tau), jnp.sin(tau)], -1)
    centre, rotation = _frame(design, pose)
    ends = centre[None, :] + (geometry.platform_points(design) + plat) @ rotation.T
    starts = geometry.base_points(design) + base + inputs[:, None] * a
    lengths = geometry.limb_lengths(design) + jnp.sum(hinges, axis=-1) + struts
    return jnp.sqrt(jnp.sum((ends - starts) ** 2, axis=-1)) - lengths


def pose_error(design: Design, pose, target):
    """[position difference (3,) mm, rotation vector of R(pose) R(target)^T (3,) rad]."""
    c1, r1 = _frame(design, pose)
    c0, r0 = _frame(design, target)
    return jnp.concatenate([c1 - c0, log_so3(r1 @ r0.T)])


@batching.jit
def _pose_errors(design, poses, targets):
    return jax.vmap(pose_error, in_axes=(None, 0, 0))(design, poses, targets)


def pose_errors(design: Design, poses, targets) -> np.ndarray:
    """`pose_error` of each row: poses (n, 6) against targets (n, 6) [mm, rad] (a bench's
    prediction against its reading, say), (n, 6) [mm, rad]."""
    poses, targets = _as_poses(poses), _as_poses(targets)
    if poses.shape != targets.shape:
        raise ValueError(f"poses {poses.shape} and targets {targets.shape} differ in shape")
    return np.asarray(_pose_errors(design, poses, targets))


def _geometric_sensitivity_one(design, target):
    inputs = ik_one(design, target)[0]
    zero = jnp.zeros(N_GEOMETRIC)
    jp = jax.jacfwd(lambda p: closure(design, inputs, p, zero))(target)
    jg = jax.jacfwd(lambda g: closure(design, inputs, target, g))(zero)
    dpose = -jnp.linalg.solve(jp, jg)                                  # pose per deviation
    de = jax.jacfwd(lambda p: pose_error(design, p, target))(target)
    return de @ dpose


def _compliance_design(design, c):
    return with_leaves(design, {
        "hinge_radius": design.hinge_radius + c[0],
        "hinge_material.youngs_modulus": design.hinge_material.youngs_modulus * (1.0 + c[1]),
        "strut_material.youngs_modulus": design.strut_material.youngs_modulus * (1.0 + c[2])})


def _compliance_poses(design, inputs, load, c):
    return solve_forward(_compliance_design(design, c), inputs, load).pose


@batching.jit
def _sensitivities(design, targets, load):
    geometric = jax.vmap(_geometric_sensitivity_one, in_axes=(None, 0))(design, targets)
    eq = solve_inverse(design, targets, load)
    jc = jax.jacfwd(lambda c: _compliance_poses(design, eq.inputs, load, c))(jnp.zeros(3))
    de = jax.vmap(jax.jacfwd(lambda p, t: pose_error(design, p, t)), in_axes=(0, 0))(
        targets, targets)
    compliant = jnp.einsum("nij,njk->nik", de, jc)
    return jnp.concatenate([geometric, compliant], axis=-1), eq.inputs, eq.converged


class ErrorBudget(NamedTuple):
    """The as-built pose error at each target pose, to first order (batched like the poses, n).

    Attributes:
        poses: (n, 6) target poses [mm, rad].
        sensitivity: (n, 6, 69) d error / d deviation (`GROUPS` order): mm or rad per mm, rad or
            relative unit.
        covariance: (n, 6, 6) of the error [mm, rad].
        rms_position, rms_rotation: (n,) sqrt of the expected |position error|^2, mm, and
            |rotation error|^2, rad.
        p99_position, p99_rotation: (n,) 99th percentiles of |position error| mm and |rotation
            error| rad under the linear model (sampled, `samples` machines).
        position_share: {group: (n,)} each group's share of the position variance.
        inputs: (n, 6) the commanded inputs (the nominal compliant inverse), mm.
    """

    poses: np.ndarray
    sensitivity: np.ndarray
    covariance: np.ndarray
    rms_position: np.ndarray
    rms_rotation: np.ndarray
    p99_position: np.ndarray
    p99_rotation: np.ndarray
    position_share: dict
    inputs: np.ndarray


def _as_poses(poses):
    poses = np.asarray(poses, np.float64)
    poses = poses[None] if poses.ndim == 1 else poses
    if poses.ndim != 2 or poses.shape[1] != 6 or not np.all(np.isfinite(poses)):
        raise ValueError(f"poses must be finite, shape (n, 6) [mm, rad], got {poses.shape}")
    return poses


def _load(load):
    load = np.zeros(6) if load is None else np.asarray(load, np.float64)
    if load.shape != (6,) or not np.all(np.isfinite(load)):
        raise ValueError(f"load must be a finite wrench (6,) [N, N mm], got {load}")
    return load


def draw(n_machines: int, tolerances: Tolerances = Tolerances(), seed=0) -> np.ndarray:
    """Deviations of n machines (n, 69), each uniform within its tolerance (`GROUPS` order)."""
    if int(n_machines) < 1:
        raise ValueError(f"n_machines must be >= 1, got {n_machines}")
    h = half_widths(tolerances)
    return np.random.default_rng(seed).uniform(-1.0, 1.0, (int(n_machines), h.size)) * h


def error_budget(design: Design, poses, load=None, tolerances: Tolerances = Tolerances(),
                 samples: int = 20_000, seed=0) -> ErrorBudget:
    """The first-order error budget (`ErrorBudget`) of `design` built to `tolerances` at target
    poses (n, 6) [mm, rad] under `load` [N, N mm] (zero by default).

    Raises:
        ValueError: a negative tolerance (named), poses or load of the wrong shape, or a nominal
            inverse solve that did not converge (the commanded inputs would be wrong).
    """
    poses, load = _as_poses(poses), _load(load)
    h = half_widths(tolerances)
    s, inputs, converged = (np.asarray(x) for x in _sensitivities(design, poses, load))
    if not np.all(converged):
        raise ValueError(f"the nominal inverse did not converge at poses "
                         f"{np.flatnonzero(~converged)}")
    variance = h**2 / 3.0                                              # uniform in +-h
    cov = np.einsum("nik,k,njk->nij", s, variance, s)
    linear = np.einsum("nik,mk->mni", s, draw(samples, tolerances, seed))
    pos, rot = np.linalg.norm(linear[..., :3], axis=-1), np.linalg.norm(linear[..., 3:], axis=-1)
    share, start = {}, 0
    total = np.trace(cov[:, :3, :3], axis1=1, axis2=2)
    for name, count in GROUPS.items():
        part = s[:, :3, start:start + count]
        share[name] = np.einsum("nik,k,nik->n", part, variance[start:start + count], part) \
            / np.where(total > 0, total, 1.0)
        start += count
    return ErrorBudget(poses, s, cov, np.sqrt(total),
                       np.sqrt(np.trace(cov[:, 3:, 3:], axis1=1, axis2=2)),
                       np.percentile(pos, 99, axis=0), np.percentile(rot, 99, axis=0), share,
                       inputs)


def _rigid_fk_deviated(design, inputs, target, g, iterations=8):
    """The pose of the machine with geometric deviations g at the inputs, by Newton from the
    target (8 steps: quadratic from 1e-2 mm); (pose, max |closure| mm)."""
    def step(pose, _):
        r = closure(design, inputs, pose, g)
        j = jax.jacfwd(lambda p: closure(design, inputs, p, g))(pose)
        return pose - jnp.linalg.solve(j, r), None

    pose = jax.lax.scan(step, target, None, length=iterations)[0]
    return pose, jnp.max(jnp.abs(closure(design, inputs, pose, g)))


@batching.jit
def _geometric_errors(design, targets, deviations):
    def one_machine(g):
        def one_pose(target):
            inputs = ik_one(design, target)[0]
            pose, res = _rigid_fk_deviated(design, inputs, target, g)
            return pose_error(design, pose, target), res
        return jax.vmap(one_pose)(targets)
    return jax.lax.map(one_machine, deviations)


@batching.jit
def _compliance_errors(design, targets, inputs, load, deviations):
    def one_machine(c):
        eq = solve_forward(_compliance_design(design, c), inputs, load)
        return (jax.vmap(lambda p, t: pose_error(design, p, t))(eq.pose, targets),
                jnp.all(eq.converged))
    return jax.lax.map(one_machine, deviations, batch_size=50)


class MonteCarlo(NamedTuple):
    """As-built pose errors of drawn machines (m machines, n poses).

    Attributes:
        deviations: (m, 69) each machine's deviations (`GROUPS` order).
        errors: (m, n, 6) their pose errors [mm, rad]: geometric plus compliance.
        rms_position, rms_rotation, p99_position, p99_rotation: (n,) over the machines, mm and
            rad.
        max_closure: The rigid solves' largest loop-closure residual, mm.
        converged: Every compliant forward solve converged.
    """

    deviations: np.ndarray
    errors: np.ndarray
    rms_position: np.ndarray
    rms_rotation: np.ndarray
    p99_position: np.ndarray
    p99_rotation: np.ndarray
    max_closure: float
    converged: bool


def monte_carlo(design: Design, poses, load=None, tolerances: Tolerances = Tolerances(),
                n_machines: int = 1000, seed=0, inputs=None) -> MonteCarlo:
    """Draws `n_machines` machines (`draw`) and solves each at the target poses (n, 6): the rigid
    loop closure with its geometric deviations at the rigid inputs, and the compliant forward
    solve with its compliance deviations at the nominal compliant inputs (`inputs`, the
    nominal inverse under `load` where None), their errors summed (`MonteCarlo`)."""
    poses, load = _as_poses(poses), _load(load)
    deviations = draw(n_machines, tolerances, seed)
    if inputs is None:
        eq = solve_inverse(design, poses, load)
        inputs = np.asarray(eq.inputs)
    geometric, closure_res = _geometric_errors(design, poses, deviations[:, :N_GEOMETRIC])
    compliance, ok = _compliance_errors(design, poses, jnp.asarray(inputs), load,
                                        deviations[:, N_GEOMETRIC:])
    errors = np.asarray(geometric) + np.asarray(compliance)
    pos, rot = np.linalg.norm(errors[..., :3], axis=-1), np.linalg.norm(errors[..., 3:], axis=-1)
    return MonteCarlo(deviations, errors, np.sqrt(np.mean(pos**2, axis=0)),
                      np.sqrt(np.mean(rot**2, axis=0)), np.percentile(pos, 99, axis=0),
                      np.percentile(rot, 99, axis=0), float(np.max(closure_res)),
                      bool(np.all(ok)))


def built_machine(design: Design, deviations, slider_offsets=None) -> Design:
    """The machine built with `deviations` (69,) (`GROUPS` order, e.g. a row of `draw`) as an
    as-built `Design`: its base and platform point errors, each limb's hinge and strut length
    deviations summed into its `limb_length_errors` (their geometric effect; their effect on
    each hinge's compliance, 0.3 % for 0.02 mm of a 7 mm hinge, is left out: a design has one
    hinge length), slider angles and tilts moved, the hinge radius moved and both moduli scaled;
    `slider_offsets` (6,) mm, zero by default (no tolerance of the table: an encoder's zero)."""
    g = jnp.asarray(deviations, jnp.float64)
    if g.shape != (N_GEOMETRIC + 3,):
        raise ValueError(f"deviations must have shape ({N_GEOMETRIC + 3},) (GROUPS), got "
                         f"{g.shape}")
    base, plat, hinges, struts, angles = _split(g[:N_GEOMETRIC])
    offsets = jnp.zeros(N_LIMBS) if slider_offsets is None else jnp.asarray(slider_offsets)
    built = with_errors(design, base_point_errors=base, platform_point_errors=plat,
                        limb_length_errors=jnp.sum(hinges, axis=-1) + struts,
                        slider_offsets=offsets)
    return with_leaves(_compliance_design(built, g[N_GEOMETRIC:]), {
        "slider_angles": design.slider_angles + angles[:, 0],
        "slider_tilts": design.slider_tilts + angles[:, 1]})


def random_machine(design: Design, deviations, rng, slider_offset: float = 0.0,
                   hinge_radii: bool = True, tolerances: Tolerances = None) -> Design:
    """A machine as a bench meets it: `built_machine` of `deviations` (69,) (a row of `draw`)
    with each slider's zero offset drawn uniformly within +-`slider_offset` mm and, with
    `hinge_radii`, each of its twelve hinges' radius moved on top, uniformly within the table's
    +-hinge_radius (mm). `rng`: a numpy Generator, drawn in that order (offsets, radii)."""
    tolerances = Tolerances() if tolerances is None else check_tolerances(tolerances)
    machine = built_machine(design, deviations, rng.uniform(-slider_offset, slider_offset,
                                                            N_LIMBS))
    if not hinge_radii:
        return machine
    r = tolerances.hinge_radius
    return with_errors(machine, hinge_radius_errors=rng.uniform(-r, r, (N_LIMBS, 2)))
