"""Clearances and collisions of the mechanism's parts: smooth, differentiable, conservative.

The parts (lengths in mm):
- limbs: each element of a limb a capsule (a cylinder with hemispherical ends, which contains the
  cylinder) about the segment between its two nodes, of the hinge radius on the hinges' elements
  and the strut radius on the strut's; the nodes those of a solved equilibrium (`limb_nodes`)
  or the straight limbs of rigid kinematics (`rigid_limb_nodes`);
- the platform: a rigid disc of `Design.platform_radius` and `Design.platform_thickness`, its
  mid-plane through the attachment points, which sit on its rim;
- the base plane z = 0, through the slider ends at home; the rails and carriages lie below it;
- carriages: boxes `Carriage.length` along the rail, `Carriage.width` across it (horizontal),
  `Carriage.height` below the slider end, which sits on the middle of the top face; swept along
  the travel (`stroke_min` .. `stroke_max`).

The clearances (`Clearances`), each a signed distance, mm, negative where parts overlap:
- limb_limb: the least surface distance between two elements of different limbs;
- limb_platform: the least distance from the disc of every limb element but the platform
  hinge's (clamped into the rim), less the element's radius;
- platform_below: how far below the disc's lower face the platform hinge's far end (its junction
  with the strut) lies: the limb meets the platform from below;
- platform_outside: how far outside the rim's tangent plane that end lies: the platform hinge
  leaves the rim outwards, not through the disc (with the attachment on the rim's mid-height,
  where the disc's surface is the rim, a hinge whose far end lies outside passes outside);
- limb_base: the least height above the base plane, less the radius, of every node from each
  base hinge's far end on (the base hinge's own start sits on its carriage);
- carriage: the least gap between the swept footprints of two carriages projected onto the base
  plane, by the separating-axis theorem: the largest gap along the four edge normals (taken
  smoothly from below, `carriage_gaps`), a lower bound of the distance between the footprints,
  itself a lower bound of the distance between the swept boxes (projection shortens distances).

Smooth minima (`smooth_min`, -T log sum exp(-d / T)) are lower bounds of the exact minima, by at
most T ln(n): a constraint on them errs on the safe side (`tests/test_clearance.py` checks them
against python-fcl's capsule, cylinder and box distances).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import geometry
from ..compliant import limb as limb_mod
from ..core import batching, smooth
from ..core.rotation import euler_to_matrix
from ..design import N_LIMBS, Design
from ..kinematics import ik_one, platform_points_world


LIMB_GAP_MM = 2.0
"""Least surface distance between two limbs and between a limb and the platform, mm: about the
hinges' worst deflection off the straight limb under the load (0.3 mm for the
paper's designs) and a machining margin."""

TEMPERATURE_MM = 0.05
"""Temperature of the clearances' smooth minima, mm: below the exact minimum by at most
T ln(n), 0.34 mm over the loop estimator's 64 poses x 15 limb pairs (only near-minimal terms
count: T ln 2 = 0.03 mm for two equal ones)."""


class Carriage(NamedTuple):
    """A slider's carriage, mm: a compact linear stage 25 mm square (a miniature stage's footprint) and
    10 mm high (the carriage of a miniature profile rail, e.g. size 9-12)."""

    length: float = 25.0
    width: float = 25.0
    height: float = 10.0


class Clearances(NamedTuple):
    """Signed clearances, mm (see the module docstring), each batched like the poses: the exact
    minimum over the limb pairs, limbs or carriage pairs (`carriage` is the design's: it does
    not depend on the pose)."""

    limb_limb: jax.Array
    limb_platform: jax.Array
    platform_below: jax.Array
    platform_outside: jax.Array
    limb_base: jax.Array
    carriage: jax.Array


FIELDS = Clearances._fields

LIMB_PAIRS = tuple((i, j) for i in range(N_LIMBS) for j in range(i + 1, N_LIMBS))
_PAIRS = np.array(LIMB_PAIRS)


def smooth_min(x, temperature=TEMPERATURE_MM, axis=None):
    """-T log(sum(exp(-x / T))): a smooth lower bound of the minimum, by at most T ln(n), mm
    (`core.smooth.smooth_min`)."""
    return smooth.smooth_min(x, temperature, axis=axis)


def _safe_norm(v):
    s = jnp.sum(v * v, axis=-1)
    ok = s > 1e-24
    return jnp.where(ok, jnp.sqrt(jnp.where(ok, s, 1.0)), 0.0)


def _closest_parameters(p0, p1, q0, q1):
    """(s, t) in [0, 1]^2 of the closest points p0 + s (p1 - p0), q0 + t (q1 - q0) of two
    segments (Ericson, Real-Time Collision Detection, 2005, sec. 5.1.9)."""
    d1, d2, r = p1 - p0, q1 - q0, p0 - q0
    a, e = jnp.sum(d1 * d1, -1), jnp.sum(d2 * d2, -1)
    b, c, f = jnp.sum(d1 * d2, -1), jnp.sum(d1 * r, -1), jnp.sum(d2 * r, -1)
    denom = a * e - b * b
    parallel = denom <= 1e-12 * a * e
    s = jnp.where(parallel, 0.0, jnp.clip((b * f - c * e) / jnp.where(parallel, 1.0, denom),
                                          0.0, 1.0))
    t = (b * s + f) / e
    s = jnp.where(t < 0.0, jnp.clip(-c / a, 0.0, 1.0),
                  jnp.where(t > 1.0, jnp.clip((b - c) / a, 0.0, 1.0), s))
    return s, jnp.clip(t, 0.0, 1.0)


def segment_distance(p0, p1, q0, q1):
    """Least distance between the segments p0-p1 and q0-q1 (points (..., 3), mm). Differentiable:
    the closest points' parameters are held (their derivative does not enter the distance's, at
    a unique pair of closest points)."""
    s, t = jax.lax.stop_gradient(_closest_parameters(p0, p1, q0, q1))
    return _safe_norm(p0 + s[..., None] * (p1 - p0) - q0 - t[..., None] * (q1 - q0))


def element_radii(design: Design):
    """The radius of each element of a limb, hinge - strut - hinge, (n_e,) mm."""
    nh, ns = design.elements_per_hinge, design.elements_per_strut
    return jnp.concatenate([jnp.full(nh, design.hinge_radius), jnp.full(ns, design.strut_radius),
                            jnp.full(nh, design.hinge_radius)])


def _nodes_one(design, inputs, positions, centre, rotation):
    slider = geometry.base_points(design) + inputs[:, None] * geometry.slider_directions(design)
    end = centre[None, :] + geometry.platform_points(design) @ rotation.T
    return jnp.concatenate([slider[:, None], positions, end[:, None]], axis=1)


def limb_nodes(design: Design, eq):
    """The limbs' nodes at a solved equilibrium `eq` (`mechanism.Equilibrium`, one or a batch),
    slider end to platform end, (..., 6, n_e + 1, 3) mm (differentiable)."""
    lead = eq.pose.shape[:-1]
    flat = [jnp.reshape(x, (-1,) + x.shape[len(lead):])
            for x in (eq.inputs, eq.limbs.positions, eq.centre, eq.rotation)]
    nodes = jax.vmap(_nodes_one, in_axes=(None, 0, 0, 0, 0))(design, *flat)
    return nodes.reshape(lead + nodes.shape[1:])


def rigid_limb_nodes(design: Design, pose):
    """Straight limbs at rigid IK of one pose (6,): nodes (6, n_e + 1, 3) mm at the mesh's node
    fractions (at home the unloaded equilibrium's, exactly: the limbs are straight there)."""
    fractions = limb_mod.limb_mesh(design).fractions
    inputs = ik_one(design, pose)[0]
    start = geometry.base_points(design) + inputs[:, None] * geometry.slider_directions(design)
    end = platform_points_world(design, pose)
    return start[:, None] + fractions[None, :, None] * (end - start)[:, None]


def pose_frame(design: Design, pose):
    """(centre (3,), rotation (3, 3)) of the platform at a pose [mm, rad] (one)."""
    centre = jnp.stack([pose[0], pose[1], geometry.home_height(design) + pose[2]])
    return centre, euler_to_matrix(pose[3:])


def _limb_limb(nodes, radii):
    """Surface distances between the elements of each limb pair, (15, n_e, n_e) mm, one
    state."""
    a, b = nodes[:, :-1], nodes[:, 1:]                                 # (6, n_e, 3)
    i, j = _PAIRS[:, 0], _PAIRS[:, 1]
    d = segment_distance(a[i][:, :, None], b[i][:, :, None], a[j][:, None], b[j][:, None])
    return d - radii[None, :, None] - radii[None, None, :]


_GOLDEN = 0.5 * (np.sqrt(5.0) - 1.0)


def _disc_distance(local, radius, half):
    """Signed distance (mm) of points in the platform frame from the disc (radius, half
    thickness): exact, negative inside (a convex set's signed distance, itself convex)."""
    rho = _safe_norm(local[..., :2])
    q = jnp.stack([rho - radius, jnp.abs(local[..., 2]) - half], axis=-1)
    return _safe_norm(jnp.maximum(q, 0.0)) + jnp.minimum(jnp.max(q, axis=-1), 0.0)


def segment_disc_distance(p0, p1, radius, half, iterations=48):
    """Least signed distance of the segments p0-p1 (platform frame) from the disc: a golden-section
    search of the convex distance along each segment (48 steps: the interval 1e-10 of the
    segment), differentiable at the minimiser held fixed."""
    f = lambda s: _disc_distance(p0 + s[..., None] * (p1 - p0), radius, half)

    def step(_, bracket):
        lo, hi = bracket
        x1, x2 = hi - _GOLDEN * (hi - lo), lo + _GOLDEN * (hi - lo)
        left = f(x1) < f(x2)
        return jnp.where(left, lo, x1), jnp.where(left, x2, hi)

    zero = jnp.zeros(p0.shape[:-1])
    lo, hi = jax.lax.fori_loop(0, iterations, step, (zero, zero + 1.0))
    s = jax.lax.stop_gradient(0.5 * (lo + hi))
    ends = jnp.minimum(f(zero), f(zero + 1.0))                        # a minimum at an end
    return jnp.minimum(f(s), ends)


def _platform(design, nodes, radii, centre, rotation):
    """(limb_platform per element (6, n_e - n_h), platform_below (6,), platform_outside (6,))
    mm, one state."""
    nh = design.elements_per_hinge
    local = (nodes - centre[None, None, :]) @ rotation                              # platform frame
    half = 0.5 * design.platform_thickness
    a, b = local[:, :-1 - nh], local[:, 1:-nh]                         # all but the last nh
    d = segment_disc_distance(a, b, design.platform_radius, half) - radii[None, :-nh]
    junction = local[:, -1 - nh]
    rim = local[:, -1]
    outward = rim[:, :2] / _safe_norm(rim[:, :2])[:, None]
    outside = jnp.sum((junction[:, :2] - rim[:, :2]) * outward, axis=-1)
    return d, -junction[:, 2] - half, outside


def _limb_base(design, nodes):
    """Height above the base plane less the radius of every node from the base hinge's far end
    on, (6, n_e + 1 - n_h) mm (the radius at a node: that of the thicker element there)."""
    nh = design.elements_per_hinge
    r = element_radii(design)
    node_radius = jnp.maximum(jnp.concatenate([r[:1], r]), jnp.concatenate([r, r[-1:]]))
    return nodes[:, nh:, 2] - node_radius[None, nh:]


def carriage_footprints(design: Design, carriage: Carriage = Carriage()):
    """The carriages' swept footprints on the base plane, rectangles (centre (6, 2), unit axes
    (6, 2, 2) along and across the rail's projection, half extents (6, 2)), mm."""
    a = geometry.slider_directions(design)
    base = geometry.base_points(design)
    along = a[:, :2] / _safe_norm(a[:, :2])[:, None]
    across = jnp.stack([-along[:, 1], along[:, 0]], axis=-1)
    up = jnp.cross(a, jnp.concatenate([across, jnp.zeros((N_LIMBS, 1))], axis=-1))
    travel = design.stroke_max - design.stroke_min
    middle = 0.5 * (design.stroke_max + design.stroke_min)
    centre = base + middle * a - 0.5 * carriage.height * up
    # |sin tau| from above, smooth at a level rail (1e-3: the extent 5e-3 mm longer there)
    cos_tau, sin_tau = _safe_norm(a[:, :2]), jnp.sqrt(a[:, 2] ** 2 + 1e-6)
    half = jnp.stack([0.5 * (carriage.length + travel) * cos_tau + 0.5 * carriage.height * sin_tau,
                      jnp.full(N_LIMBS, 0.5 * carriage.width)], axis=-1)
    return centre[:, :2], jnp.stack([along, across], axis=1), half


def carriage_gaps(design: Design, carriage: Carriage = Carriage()):
    """Separating-axis gaps between the swept footprints of each pair of carriages (15,), mm
    (see the module docstring: a lower bound of their distance, negative where they overlap).
    The largest gap over the four axes is taken smoothly and from below, T log sum exp(g / T)
    - T ln 4 (T = `TEMPERATURE_MM`, at most 0.07 mm below): a mirror-symmetric pair has two equal
    gaps, where the exact maximum has no derivative."""
    centre, axes, half = carriage_footprints(design, carriage)
    i, j = _PAIRS[:, 0], _PAIRS[:, 1]
    normals = jnp.concatenate([axes[i], axes[j]], axis=1)              # (15, 4, 2)

    def reach(ax, h):
        return jnp.sum(h[:, None, :] * jnp.abs(jnp.einsum("pkd,ped->pke", normals, ax)), -1)

    offset = jnp.abs(jnp.einsum("pkd,pd->pk", normals, centre[j] - centre[i]))
    gaps = offset - reach(axes[i], half[i]) - reach(axes[j], half[j])
    return smooth.smooth_max(gaps, TEMPERATURE_MM, axis=-1) - TEMPERATURE_MM * np.log(4.0)


def clearances_one(design: Design, nodes, centre, rotation,
                   carriage: Carriage = Carriage()) -> Clearances:
    """Every clearance (`Clearances`) of one state: the limbs' nodes (6, n_e + 1, 3) and the
    platform's centre (3,) and rotation (3, 3), mm."""
    per = pair_clearances(design, nodes, centre, rotation)
    return Clearances(*(jnp.min(per[name]) for name in FIELDS[:-1]),
                      jnp.min(carriage_gaps(design, carriage)))


def pair_clearances(design: Design, nodes, centre, rotation):
    """The clearances per pair or limb of one state, for finding what touches: {"limb_limb":
    (15,) in `LIMB_PAIRS` order, "limb_platform", "platform_below", "platform_outside",
    "limb_base": (6,) per limb}, mm."""
    elements = _element_clearances(design, nodes, centre, rotation)
    return {name: jnp.min(x.reshape(x.shape[0], -1), axis=-1) for name, x in elements.items()}


def _element_clearances(design, nodes, centre, rotation):
    """The clearances per element (pair) of one state: {"limb_limb": (15, n_e, n_e),
    "limb_platform": (6, n_e - n_h), "platform_below", "platform_outside": (6,), "limb_base":
    (6, n_e + 1 - n_h)}, mm."""
    radii = element_radii(design)
    platform, below, outside = _platform(design, nodes, radii, centre, rotation)
    return {"limb_limb": _limb_limb(nodes, radii), "limb_platform": platform,
            "platform_below": below, "platform_outside": outside,
            "limb_base": _limb_base(design, nodes)}


def equilibrium_clearances(design: Design, eq, carriage: Carriage = Carriage()) -> Clearances:
    """`Clearances` at solved equilibria (`mechanism.Equilibrium`, batched like its poses)."""
    nodes = limb_nodes(design, eq)
    lead = eq.pose.shape[:-1]
    flat = (nodes.reshape((-1,) + nodes.shape[len(lead):]), eq.centre.reshape(-1, 3),
            eq.rotation.reshape(-1, 3, 3))
    out = jax.vmap(clearances_one, in_axes=(None, 0, 0, 0, None))(design, *flat, carriage)
    return jax.tree_util.tree_map(lambda x: x.reshape(lead), out)


def rigid_clearances(design: Design, poses, carriage: Carriage = Carriage()) -> Clearances:
    """`Clearances` of the straight limbs at rigid IK of poses (..., 6) [mm, rad]."""
    poses = jnp.asarray(poses, jnp.float64)
    lead = poses.shape[:-1]

    def one(pose):
        return clearances_one(design, rigid_limb_nodes(design, pose), *pose_frame(design, pose),
                              carriage)

    out = jax.vmap(one)(poses.reshape(-1, 6))
    return jax.tree_util.tree_map(lambda x: x.reshape(lead), out)


def smooth_clearances(design: Design, nodes, centres, rotations, carriage: Carriage = Carriage(),
                      temperature=TEMPERATURE_MM) -> Clearances:
    """Each clearance's smooth minimum (`smooth_min`, a lower bound) over a batch of states
    (nodes (n, 6, n_e + 1, 3), centres (n, 3), rotations (n, 3, 3)) and its limb pairs, limbs or
    carriage pairs, mm: what an optimiser constrains (`optimize.objectives`). Taken over every
    element (pair), not over the pairs' exact minima: a tie between two elements, where an
    exact minimum has no derivative, is smooth here."""
    per = jax.vmap(_element_clearances, in_axes=(None, 0, 0, 0))(design, nodes, centres,
                                                                 rotations)
    values = {**per, "carriage": carriage_gaps(design, carriage)}
    return Clearances(*(smooth_min(jnp.ravel(values[name]), temperature) for name in FIELDS))


class Gaps(NamedTuple):
    """The least clearance each of `Clearances` must keep, mm (`LIMB_GAP_MM` for limbs against
    limbs and the platform; the rest must only not overlap)."""

    limb_limb: float = LIMB_GAP_MM
    limb_platform: float = LIMB_GAP_MM
    platform_below: float = 0.0
    platform_outside: float = 0.0
    limb_base: float = 0.0
    carriage: float = 0.0


def margins(c: Clearances, gaps: Gaps = Gaps()) -> Clearances:
    """Each clearance less its least allowed value, mm (>= 0: met)."""
    return Clearances(*(x - g for x, g in zip(c, gaps, strict=True)))


_HOME = batching.jit(lambda d, c: rigid_clearances(d, jnp.zeros(6), c))


def check_clearances(design: Design, gaps: Gaps = Gaps(), carriage: Carriage = Carriage()):
    """Raises ValueError naming each clearance below its least value at home (the straight
    limbs, which are the unloaded equilibrium there); returns the home `Clearances` as floats."""
    home = Clearances(*(float(x) for x in _HOME(design, carriage)))
    short = [f"{name} {value:.3f} mm < {least} mm" for name, value, least
             in zip(FIELDS, home, gaps, strict=True) if not value >= least]
    if short:
        raise ValueError("the design's parts collide or come too close at home: "
                         + "; ".join(short) + " (mechanism.analysis.clearance)")
    return home
