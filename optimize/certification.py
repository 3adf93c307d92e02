"""Constraints over the whole claimed workspace: worst poses, the exchange method, certificates.

A design claims a region: every pose whose translation lies in its stress-limited workspace at
zero orientation (boundary included; the star-shaped set {t d : 0 <= t <= R(d)}, R the
stress-limited radius along d, `mechanism.analysis.workspace.stress_limited_radii`) and whose angles
lie within +-`Estimator.orientation_range` each. Its pose-dependent constraints (`POSE_CONSTRAINTS`:
hinge and strut stress, the stroke, conditioning, the platform stiffness, the first frequency
with the payload, the clearances) must hold at every one of them: a semi-infinite program
(finitely many design variables, infinitely many constraints; Hettich and Kortanek,
"Semi-infinite programming: theory, methods, and applications", SIAM Review 35(3), 1993;
Reemtsen and Rueckmann (eds.), "Semi-Infinite Programming", Kluwer, 1998).

Poses are written in region coordinates (n, 7): a unit direction d, a fraction s in [0, 1] of
R(d) along it, and the angles (`objectives.region_poses`), so a pose found for one design means
the same place in the next design's region.

- `worst_poses`: from given starts, projected gradient ascent of one constraint each over the
  pose (the solves are differentiable in the pose): a step along the normalised gradient in
  translation and angles, projected back onto the region (s clipped to [0, 1] at the new
  direction's R, the angles to their box), kept where the constraint grew, the step halved where
  it did not (grown by half where it did).
- `exchange`: the loop's exchange method (Hettich and Kortanek, sec. 7): after each outer
  iteration of the optimiser, the worst pose of each constraint over the checking poses and the
  active set is ascended, and the active set (`Estimator.active_poses` slots) keeps the worst
  found, one constraint after another, so the set grows where the design is tight; `measures`
  checks it beside the checking poses.
- `certify`: a dense set independent of the loop (`dense_coordinates`: `n_poses` poses from
  Fibonacci-sphere directions, one on each direction's boundary and the rest stratified in
  volume, angles drawn in the box with its corners), every constraint there with the full modal
  solve, then `worst_poses` from each constraint's worst; per constraint its certified margin
  and the pose where it is least. A pose that does not solve is reported with its result code
  and never counts as met.
"""

import dataclasses
import functools
import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

import mechanism as mech
from mechanism import batching, clearance as mech_clearance, modes as mech_modes
from mechanism.kinematics import condition_one

from . import objectives
from .objectives import Estimator, Limits


CERTIFIED = objectives.BUILDABLE_FINE
"""The certification's estimator: the fine rays for the region's radii, every constraint, the
full modal solve."""


ADVISORY = ("stroke",)
"""Pose constraints a certificate reports but does not decide on. "stroke": the compliant inputs'
excess over the strokes. The region's kinematic boundary is the rigid one (the paper's
workspace: rigid inverse kinematics within the strokes), so where a ray ends on a stroke the
loaded machine needs its correction beyond it, by the corrected value (20 um of a 5 mm half
stroke on (b): -0.004); the correction is the objective, and its magnitude is what this reports."""

BOUNDARY_TOL = 1e-6
"""The hinge stress's tolerance in a certificate, a share of the allowable (0.6 kPa of 575 MPa):
the region's boundary is where the stress reaches the allowable, found by regula falsi and a
linear interpolation (`mechanism.analysis.workspace.stress_limited_radii`), so the stress on it
exceeds the allowable by that interpolation's error (measured on (b): 1.8e-9 at the fine rays)."""


def pose_constraint_names(estimator: Estimator) -> list:
    """The columns of `pose_values` for an estimator."""
    return (["hinge_stress", "strut_stress", "stroke", "condition"]
            + (["pose_stiffness"] if estimator.pose_stiffness else [])
            + (["first_frequency"] if estimator.dynamics else [])
            + (list(objectives.CLEARANCE_CONSTRAINTS) if estimator.clearances else [])
            + (["capacity"] if estimator.capacity_factor else []))


def _pose_values(design, poses, limits, estimator, load_n, reduced):
    """(values (n, C) normalised as `objectives.constraints`, <= 0 met; converged (n,); result
    (n,)) of the pose constraints at poses (n, 6)."""
    load = objectives.load_wrench(load_n)
    eq = mech.solve_inverse(design, poses, load)
    half = 0.5 * (design.stroke_max - design.stroke_min)
    cols = [jnp.max(eq.hinge_stress, axis=(-2, -1)) / objectives.hinge_allowable(design, estimator)
            - 1.0,
            jnp.max(eq.strut_stress, axis=-1) / objectives.strut_allowable(design) - 1.0,
            jnp.max(jnp.maximum(eq.inputs - design.stroke_max, design.stroke_min - eq.inputs),
                    axis=-1) / half,
            jax.vmap(lambda p: condition_one(design, p, design.platform_radius))(poses)
            / limits.max_condition - 1.0]
    converged, result = eq.converged, eq.result
    if estimator.pose_stiffness:
        w = objectives.scaled_stiffness_eigenvalues(design, mech.stiffness_at(design, eq))
        cols.append(1.0 - jnp.min(w, axis=-1) / limits.min_pose_stiffness)
    if estimator.dynamics:
        if reduced:
            r = mech_modes.reduced_frequencies(design, eq, estimator.payload_kg, n_modes=1)
            f = (1.0 - mech_modes.REDUCED_BOUND) * r.frequencies_hz[:, 0]
        else:
            r = mech.modes_at(design, eq, estimator.payload_kg, n_modes=1)
            f = r.frequencies_hz[:, 0]
        cols.append(1.0 - f / limits.min_frequency)
        converged, result = converged & r.converged, result | r.result
    if estimator.clearances:
        c = mech_clearance.equilibrium_clearances(design, eq, estimator.carriage)
        cols += [(gap - value) / objectives.CLEARANCE_SCALE_MM
                 for gap, value in zip(estimator.gaps, c, strict=True)]
    if estimator.capacity_factor:
        ratio, ok = objectives.capacity_ratio(design, poses, estimator.capacity_factor * load)
        cols.append(ratio - 1.0)
        converged = converged & ok
    values = jnp.stack([jnp.broadcast_to(v, converged.shape) for v in cols], axis=-1)
    return values, converged, result


@functools.partial(batching.jit, static_argnames=("estimator", "reduced"))
def _values_program(design, poses, limits, estimator, load_n, reduced):
    return _pose_values(design, poses, limits, estimator, load_n, reduced)


@functools.partial(batching.jit, static_argnames=("estimator", "reduced"))
def _ascent_program(design, poses, which, limits, estimator, load_n, reduced):
    def picked(p):
        values, converged, result = _pose_values(design, p, limits, estimator, load_n, reduced)
        v = jnp.take_along_axis(values, which[:, None], axis=1)[:, 0]
        return jnp.sum(jnp.where(converged, v, 0.0)), (values, converged, result)

    grad, aux = jax.grad(picked, has_aux=True)(poses)
    return grad, aux


@functools.partial(batching.jit, static_argnames=("estimator",))
def _radii_program(design, directions, load_n, estimator):
    return mech.workspace.stress_limited_radii(
        design, objectives.load_wrench(load_n), objectives.hinge_allowable(design, estimator),
        directions,
        n_samples=estimator.n_samples, n_refine=estimator.n_refine)


def _limits_tree(limits: Limits):
    return jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float64), limits)


def to_poses(design, coordinates, estimator: Estimator, load_n=objectives.LOAD_N):
    """Poses (n, 6) of region coordinates (n, 7) on the host (`objectives.region_poses`), the
    radii (n,) and whether their ray searches converged."""
    c = np.asarray(coordinates, np.float64)
    d = c[:, :3] / np.linalg.norm(c[:, :3], axis=1, keepdims=True)
    radii, ok = boundary_radii(design, d, estimator, load_n)
    return np.concatenate([c[:, 3:4] * radii[:, None] * d, c[:, 4:]], axis=1), radii, ok


def boundary_radii(design, directions, estimator: Estimator, load_n=objectives.LOAD_N):
    """R(d) (n,) mm along unit directions (n, 3) on the host, each distinct direction searched
    once, in batches padded to a power of two (one compiled program per size class), and
    whether every search converged."""
    unique, inverse = np.unique(np.round(directions, 12), axis=0, return_inverse=True)
    size = max(16, 1 << int(np.ceil(np.log2(len(unique)))))
    padded = np.concatenate([unique, np.broadcast_to(unique[:1], (size - len(unique), 3))])
    radii, _, ok, _ = _radii_program(design, padded, jnp.float64(load_n), estimator)
    return np.asarray(radii)[:len(unique)][np.ravel(inverse)], bool(ok)


def _to_coordinates(poses, radii):
    t = poses[:, :3]
    norm = np.linalg.norm(t, axis=1)
    d = np.where(norm[:, None] > 1e-12, t / np.maximum(norm, 1e-300)[:, None], [0.0, 0.0, 1.0])
    s = np.clip(np.where(radii > 0, norm / np.where(radii > 0, radii, 1.0), 0.0), 0.0, 1.0)
    return np.concatenate([d, s[:, None], poses[:, 3:]], axis=1)


class Worst(NamedTuple):
    """`worst_poses`' result per start: region coordinates (k, 7), poses (k, 6) [mm, rad], the
    ascended constraint's value there (k,) (normalised, > 0 violated), every constraint's
    values (k, C), converged (k,) and result codes (k,)."""

    coordinates: np.ndarray
    poses: np.ndarray
    value: np.ndarray
    values: np.ndarray
    converged: np.ndarray
    result: np.ndarray


def physics(design, limits: Limits, estimator: Estimator, reduced: bool,
            load_n=objectives.LOAD_N):
    """The (radii, evaluate) pair `worst_poses` ascends for a design: radii(directions (k, 3))
    -> R (k,) mm, the region's boundary (`to_poses`); evaluate(poses (k, 6), which (k,)) ->
    (gradient (k, 6) of constraint which[k] at pose k, values (k, C), converged (k,), result
    (k,)), the pose constraints (`pose_constraint_names`)."""
    lim, load = _limits_tree(limits), jnp.float64(load_n)

    def radii(directions):
        return boundary_radii(design, directions, estimator, load_n)[0]

    def evaluate(poses, which):
        grad, (values, ok, result) = _ascent_program(design, poses, which, lim, estimator, load,
                                                      reduced)
        return np.asarray(grad), np.asarray(values), np.asarray(ok), np.asarray(result)

    return radii, evaluate


def worst_poses(radii, evaluate, starts, which, *, orientation_range=0.0,
                iterations: int = 8) -> Worst:
    """Projected gradient ascent of constraint `which[k]` from region coordinates `starts[k]`
    (module docstring), over the region of boundary radii(directions) and angles within
    +-orientation_range. The first step is a quarter of R in translation and of the orientation
    range in angles. A start that does not solve keeps its place (its value -inf in the
    comparison, its result reported).

    Args:
        radii, evaluate: The region and the constraints (`physics` for a design).
        starts: (k, 7) region coordinates.
        which: (k,) constraint indices (columns of evaluate's values).
        orientation_range: rad.
        iterations: Ascent steps.
    """
    x = np.array(starts, np.float64)
    which = np.asarray(which, np.int32)
    x[:, :3] /= np.linalg.norm(x[:, :3], axis=1, keepdims=True)
    span = orientation_range
    rows = np.arange(len(which))

    def at(coords):
        r = radii(coords[:, :3])
        poses = np.c_[coords[:, 3:4] * r[:, None] * coords[:, :3], coords[:, 4:]]
        grad, values, ok, result = evaluate(poses, which)
        return poses, r, grad, values, ok, result, np.where(ok, values[rows, which], -np.inf)

    state = at(x)
    poses, r, grad = state[:3]
    step_t = 0.25 * np.maximum(r, 1e-3)
    step_o = np.full(len(x), 0.25 * span)
    for _ in range(iterations):
        poses, r, grad = state[:3]
        g_t, g_o = grad[:, :3], grad[:, 3:]
        t = poses[:, :3] + step_t[:, None] * g_t / np.maximum(
            np.linalg.norm(g_t, axis=1, keepdims=True), 1e-300)
        o = poses[:, 3:]
        if span > 0:
            o = np.clip(o + step_o[:, None] * g_o / np.maximum(
                np.linalg.norm(g_o, axis=1, keepdims=True), 1e-300), -span, span)
        d = _to_coordinates(np.c_[t, o], np.ones(len(x)))[:, :3]
        x_new = _to_coordinates(np.c_[t, o], radii(d))
        trial = at(x_new)
        better = trial[-1] > state[-1]
        x = np.where(better[:, None], x_new, x)
        state = tuple(np.where(better.reshape((-1,) + (1,) * (a.ndim - 1)), a, b)
                      for a, b in zip(trial, state, strict=True))
        step_t = np.where(better, 1.5 * step_t, 0.5 * step_t)
        step_o = np.where(better, 1.5 * step_o, 0.5 * step_o)
    poses, _, _, values, ok, result, v = state
    return Worst(x, poses, v, values, ok, result)


def checking_coordinates(design, estimator: Estimator, load_n=objectives.LOAD_N) -> np.ndarray:
    """The loop's checking poses (`objectives.checking_poses`) in region coordinates."""
    poses = objectives.design_checking_poses(design, estimator, load_n)
    dirs, _ = mech.workspace.sphere_quadrature(estimator.n_theta, estimator.n_phi)
    fractions = np.repeat(np.asarray(estimator.fractions), len(dirs))
    return np.c_[np.tile(dirs, (len(estimator.fractions), 1)), fractions,
                 np.zeros((len(poses), 3))]


def exchange(design, limits: Limits, estimator: Estimator, active, load_n=objectives.LOAD_N,
             iterations: int = 4) -> np.ndarray:
    """The exchange method's update of the active set (`Estimator.active_poses` rows of region
    coordinates) for `design`: each pose constraint's worst over the checking poses and the
    active set ascended (`worst_poses`, the loop's modal model), then the slots filled with the
    worst candidates (ascended and old), taking each constraint's worst in turn, violated or
    nearest to it first."""
    slots = estimator.active_poses
    names = pose_constraint_names(estimator)
    pool = np.concatenate([checking_coordinates(design, estimator, load_n), np.asarray(active)])
    poses, _, _ = to_poses(design, pool, estimator, load_n)
    values, ok, _ = _values_program(design, poses, _limits_tree(limits), estimator,
                                    jnp.float64(load_n), estimator.reduced_modes)
    values = np.where(np.asarray(ok)[:, None], np.asarray(values), -np.inf)
    which = np.arange(len(names))
    starts = pool[np.argmax(values, axis=0)]
    found = worst_poses(*physics(design, limits, estimator, estimator.reduced_modes, load_n),
                        starts, which, orientation_range=estimator.orientation_range,
                        iterations=iterations)
    candidates = np.concatenate([found.coordinates, np.asarray(active)])
    scores = np.concatenate([np.where(found.converged[:, None], found.values, -np.inf),
                             values[-len(active):]])
    order = np.argsort(-scores, axis=0)            # per constraint, worst first
    chosen = []
    for rank in range(len(candidates)):
        for c in np.argsort(-scores[order[rank], which]):   # the tightest constraints first
            i = order[rank, c]
            if len(chosen) < slots and i not in chosen and np.isfinite(scores[i, c]):
                chosen.append(i)
    out = objectives.home_coordinates(slots)
    out[:len(chosen)] = candidates[chosen]
    return out


def fibonacci_directions(n: int) -> np.ndarray:
    """n unit vectors spread evenly over the sphere (the Fibonacci lattice), (n, 3)."""
    k = np.arange(n) + 0.5
    z = 1.0 - 2.0 * k / n
    phi = np.pi * (1.0 + 5.0**0.5) * k
    r = np.sqrt(1.0 - z**2)
    return np.c_[r * np.cos(phi), r * np.sin(phi), z]


def dense_coordinates(n_poses: int = 4096, per_direction: int = 8, orientation_range=0.0,
                      seed: int = 0) -> np.ndarray:
    """Region coordinates (n_poses, 7) filling a claimed region: n_poses / per_direction
    Fibonacci directions, on each one pose on the boundary (s = 1) and the rest stratified in
    volume (s = u^(1/3), u in equal strata, jittered); angles uniform in the box, with its
    eight corners on the first boundary poses; and home as the first pose."""
    if n_poses % per_direction or n_poses < 8 * per_direction:
        raise ValueError(f"n_poses must be a multiple of per_direction ({per_direction}) and at "
                         f"least {8 * per_direction}, got {n_poses}")
    rng = np.random.default_rng(seed)
    m = n_poses // per_direction
    d = np.repeat(fibonacci_directions(m), per_direction, axis=0)
    strata = (np.arange(per_direction - 1) + rng.random((m, per_direction - 1))) / (
        per_direction - 1)
    s = np.c_[np.ones(m), np.cbrt(strata)].reshape(-1)
    angles = orientation_range * rng.uniform(-1.0, 1.0, (n_poses, 3))
    corners = np.array(np.meshgrid(*[[-1.0, 1.0]] * 3)).reshape(3, -1).T
    angles[np.arange(8) * per_direction] = orientation_range * corners
    c = np.c_[d, s, angles]
    c[0] = [0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0]
    return c


@dataclasses.dataclass
class Certificate:
    """A design's certification (`certify`).

    Attributes:
        name: The design's name (its file, or as given).
        feasible: Every pose solved and every certified margin >= -tol (but the `ADVISORY`
            ones').
        margins: {constraint: certified margin} (-(its worst normalised value): >= 0 met; in
            the unit of `objectives.constraints`: a share of the limit, or (gap - c) / 2 mm).
        worst_poses: {constraint: the pose [mm, rad] where it is least}.
        dense_margins: {constraint: its margin over the dense set alone (before the ascent)}.
        failures: [(pose, result code, its description)] of the poses that did not solve.
        poses: How many poses were solved (dense set and ascent).
        seconds: Wall time, s.
        values: {constraint: its least value in its own unit at the worst pose} (MPa, Hz,
            N/mm, mm, or the condition number).
    """

    name: str
    feasible: bool
    margins: dict
    worst_poses: dict
    dense_margins: dict
    failures: list
    poses: int
    seconds: float
    values: dict

    @property
    def worst_constraint(self) -> str:
        """The deciding constraint of least margin (`ADVISORY` ones aside)."""
        return min((c for c in self.margins if c not in ADVISORY), key=self.margins.get)

    def as_dict(self) -> dict:
        """The certificate as a JSON-ready dict, with "worst_constraint"."""
        return {**dataclasses.asdict(self), "worst_constraint": self.worst_constraint}


def _check_region(design, estimator, name):
    span = estimator.orientation_range
    if span > 0:
        corners = np.array(np.meshgrid(*[[-span, span]] * 3)).reshape(3, -1).T
        poses = np.c_[np.zeros((8, 3)), corners]
        inputs, reachable = mech.rigid_ik(design, poses)
        inside = np.all(np.asarray(mech.within_stroke(design, inputs)), axis=1)
        if not (np.all(np.asarray(reachable)) and np.all(inside)):
            raise ValueError(f"design {name!r} cannot reach the orientation range +-{span} rad "
                             f"(+-{np.degrees(span):.3g} deg) even at home: a corner of the box is "
                             "beyond its strokes or has no rigid inverse")


def _physical(name, value, design, limits, estimator):
    """A normalised constraint value back in its own unit (the least / largest value)."""
    if name == "hinge_stress":
        return float((value + 1.0) * objectives.hinge_allowable(design, estimator))
    if name == "capacity":
        return float(value + 1.0)
    if name == "strut_stress":
        return float((value + 1.0) * objectives.strut_allowable(design))
    if name == "stroke":
        return float(value * 0.5 * (design.stroke_max - design.stroke_min))
    if name == "condition":
        return float((value + 1.0) * limits.max_condition)
    if name == "pose_stiffness":
        return float((1.0 - value) * limits.min_pose_stiffness)
    if name == "first_frequency":
        return float((1.0 - value) * limits.min_frequency)
    field = name.removeprefix("clearance_")
    gap = estimator.gaps._asdict()[field]
    return float(gap - value * objectives.CLEARANCE_SCALE_MM)


def certify(design, limits: Limits, estimator: Estimator = CERTIFIED, *, n_poses: int = 4096,
            starts_per_constraint: int = 2, iterations: int = 8, seed: int = 0,
            name=None, load_n=objectives.LOAD_N, tol: float = objectives.FEASIBLE_TOL,
            progress: bool = False) -> Certificate:
    """Certifies a design's pose constraints over its whole claimed region (module docstring):
    the dense set, then the worst-pose ascent from each constraint's `starts_per_constraint`
    worst poses, with the full modal solve.

    Args:
        design: A `mechanism.Design`, or the path of a design file (`mechanism.load_design`).
        limits: The limits (`certified_limits`, or any with every one the estimator needs).
        estimator: The region's rays and orientation range, the constraints measured.
        n_poses: Poses of the dense set (>= 4096 for a certificate of record).
        starts_per_constraint, iterations: The ascent's starts and steps.
        seed: The dense set's draws.
        name: The design's name in the certificate (default: the file's path, or "design").
        load_n: The load along -z, N.
        tol: A margin >= -tol counts as met (`objectives.FEASIBLE_TOL`).
        progress: Print the stages.

    Returns:
        Certificate. Raises ValueError where the region is empty or the orientation range cannot
        be reached (naming the design and the range).
    """
    import time

    if not isinstance(design, mech.Design):
        name = str(design) if name is None else name
        design = mech.load_design(design)
    name = name or "design"
    t0 = time.perf_counter()
    estimator = dataclasses.replace(estimator, reduced_modes=False, active_poses=0)
    if estimator.dynamics and not (math.isfinite(limits.min_frequency)
                                   and limits.min_frequency > 0):
        raise ValueError("certify: limits.min_frequency must be set (Hz) for the dynamics")
    if estimator.pose_stiffness and not (math.isfinite(limits.min_pose_stiffness)
                                         and limits.min_pose_stiffness > 0):
        raise ValueError("certify: limits.min_pose_stiffness must be set (N/mm)")
    _check_region(design, estimator, name)
    names = pose_constraint_names(estimator)
    coords = dense_coordinates(n_poses, orientation_range=estimator.orientation_range, seed=seed)
    poses, radii, rays_ok = to_poses(design, coords, estimator, load_n)
    if not np.any(radii > 0):
        raise ValueError(f"design {name!r} claims an empty region: its stress-limited workspace "
                         "at zero orientation has no radius (home above the allowable stress)")
    if progress:
        print(f"certify {name}: {n_poses} poses, {len(names)} constraints", flush=True)
    values, ok, result = _values_program(design, poses, _limits_tree(limits), estimator,
                                         jnp.float64(load_n), False)
    values, ok, result = np.asarray(values), np.asarray(ok), np.asarray(result)
    failures = [(poses[i].tolist(), int(result[i]), mech.describe(int(result[i])))
                for i in np.flatnonzero(~ok)]
    masked = np.where(ok[:, None], values, -np.inf)
    dense_worst = masked.max(axis=0)
    k = starts_per_constraint
    starts = np.argsort(-masked, axis=0)[:k].T.reshape(-1)       # (C * k,) pose indices
    which = np.repeat(np.arange(len(names)), k)
    found = worst_poses(*physics(design, limits, estimator, False, load_n), coords[starts],
                        which, orientation_range=estimator.orientation_range,
                        iterations=iterations)
    failures += [(found.poses[i].tolist(), int(found.result[i]),
                  mech.describe(int(found.result[i])))
                 for i in np.flatnonzero(~found.converged)]
    margins, where, physical = {}, {}, {}
    for c, cname in enumerate(names):
        mine = which == c
        best_found = np.max(np.where(found.converged[mine], found.value[mine], -np.inf))
        if best_found > dense_worst[c]:
            pose = found.poses[mine][np.argmax(np.where(found.converged[mine],
                                                        found.value[mine], -np.inf))]
            worst = best_found
        else:
            pose, worst = poses[np.argmax(masked[:, c])], dense_worst[c]
        margins[cname] = float(-worst)
        where[cname] = np.asarray(pose).tolist()
        physical[cname] = _physical(cname, worst, design, limits, estimator)
    feasible = rays_ok and not failures and all(
        m >= -(max(tol, BOUNDARY_TOL) if c == "hinge_stress" else tol)
        for c, m in margins.items() if c not in ADVISORY)
    return Certificate(name, bool(feasible), margins, where,
                       {n: float(-w) for n, w in zip(names, dense_worst, strict=True)},
                       failures, int(len(poses) + 2 * iterations * len(starts)),
                       time.perf_counter() - t0, physical)


def certified_limits(reference=None, estimator: Estimator = CERTIFIED, **options) -> Limits:
    """The limits of the certified problem from a reference design (structure (b) by default):
    `objectives.reference_limits` (stress, home stiffness and deflection, conditioning) with the
    least first frequency and the least platform stiffness over the reference's own claimed
    region, certified (`certify` with those limits unset: its worst values): a design must be no
    softer and resonate no lower anywhere in its region than the reference at its worst."""
    reference = mech.paper_design("b") if reference is None else reference
    base = objectives.reference_limits()
    probe = base._replace(min_frequency=1.0, min_pose_stiffness=1.0)
    cert = certify(reference, probe, estimator, name="reference", **options)
    return base._replace(
        min_frequency=cert.values["first_frequency"] if estimator.dynamics else math.nan,
        min_pose_stiffness=cert.values["pose_stiffness"] if estimator.pose_stiffness
        else math.nan)
