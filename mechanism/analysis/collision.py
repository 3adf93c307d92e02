"""The parts' distances by python-fcl, an independent collision library: the check of
`mechanism.analysis.clearance` (its analytic capsule-capsule distance, GJK for a capsule against the
platform's cylinder and for boxes). Host-side numpy, one state at a time; needs python-fcl
(the geometry extra).

Distances are fcl's, mm, and -inf where fcl finds contact (its unsigned distance is then 0).
"""

import numpy as np

from .. import geometry
from ..design import N_LIMBS, Design
from .clearance import LIMB_PAIRS, Carriage


def _fcl():
    try:
        import fcl
    except ImportError as e:
        raise ImportError("the collision check needs python-fcl (pip install python-fcl, the "
                          "geometry extra)") from e
    return fcl


def rotation_to(z):
    """A rotation taking e_z to the unit vector z (Rodrigues), (3, 3)."""
    k = np.cross([0.0, 0.0, 1.0], z)
    s, c = np.linalg.norm(k), z[2]
    if s < 1e-12:
        return np.eye(3) if c > 0 else np.diag([1.0, -1.0, -1.0])
    k = k / s
    K = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + s * K + (1 - c) * K @ K


def capsule(p0, p1, radius):
    """An fcl capsule of `radius` about the segment p0-p1 (mm)."""
    fcl = _fcl()
    d = np.asarray(p1, float) - np.asarray(p0, float)
    length = np.linalg.norm(d)
    return fcl.CollisionObject(fcl.Capsule(float(radius), length),
                               fcl.Transform(rotation_to(d / length),
                                             0.5 * (np.asarray(p0) + np.asarray(p1))))


def distance(o1, o2) -> float:
    """fcl's distance between two objects, mm, or -inf where they collide."""
    fcl = _fcl()
    if fcl.collide(o1, o2, fcl.CollisionRequest(), fcl.CollisionResult()):
        return -np.inf
    return fcl.distance(o1, o2, fcl.DistanceRequest(), fcl.DistanceResult())


def limb_distances(design: Design, nodes, centre, rotation, radii):
    """(limb pair distances (15,) in `LIMB_PAIRS` order, each limb's distance from the platform
    disc but its platform hinge (6,)) of one state: nodes (6, n_e + 1, 3), the platform's centre
    (3,) and rotation (3, 3), the elements' radii (n_e,), mm."""
    fcl = _fcl()
    nodes, radii = np.asarray(nodes), np.asarray(radii)
    nh = design.elements_per_hinge
    caps = [[capsule(nodes[i, e], nodes[i, e + 1], radii[e]) for e in range(len(radii))]
            for i in range(N_LIMBS)]
    pairs = np.array([min(distance(x, y) for x in caps[i] for y in caps[j])
                      for i, j in LIMB_PAIRS])
    disc = fcl.CollisionObject(
        fcl.Cylinder(float(design.platform_radius), float(design.platform_thickness)),
        fcl.Transform(np.asarray(rotation, float), np.asarray(centre, float)))
    platform = np.array([min(distance(x, disc) for x in caps[i][:-nh]) for i in range(N_LIMBS)])
    return pairs, platform


def carriage_box(design: Design, limb: int, centre_input, length, carriage: Carriage = Carriage()):
    """An fcl box of the carriage of `limb` (`mechanism.analysis.clearance.Carriage`'s width and
    height, `length` along the rail) centred at input `centre_input` mm, its top face's middle there."""
    fcl = _fcl()
    a = np.asarray(geometry.slider_directions(design))[limb]
    base = np.asarray(geometry.base_points(design))[limb]
    across = np.cross([0.0, 0.0, 1.0], a)
    across /= np.linalg.norm(across)
    up = np.cross(a, across)
    centre = base + centre_input * a - 0.5 * carriage.height * up
    return fcl.CollisionObject(fcl.Box(float(length), carriage.width, carriage.height),
                               fcl.Transform(np.stack([a, across, up], axis=1), centre))


def swept_carriage_distances(design: Design, carriage: Carriage = Carriage()):
    """fcl's distances between the carriages' boxes swept along their travel, (15,) mm."""
    lo, hi = float(design.stroke_min), float(design.stroke_max)
    boxes = [carriage_box(design, i, 0.5 * (lo + hi), carriage.length + hi - lo, carriage)
             for i in range(N_LIMBS)]
    return np.array([distance(boxes[i], boxes[j]) for i, j in LIMB_PAIRS])


def never_above(ours, theirs) -> bool:
    """ours <= fcl's distance where fcl finds the parts apart, ours < 0 where it finds contact:
    the smooth clearances never report clearance where fcl finds contact."""
    ours, theirs = np.asarray(ours), np.asarray(theirs)
    return bool(np.all(np.where(np.isfinite(theirs), ours <= theirs + 1e-9, ours < 0)))
