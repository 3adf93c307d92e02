"""The mechanism as a solid model: STL (trimesh) and STEP (build123d, where it installs).

`export_geometry(design, path, pose=None)` writes, in the base frame, mm:
- the platform: a disc of `Design.platform_radius` and `Design.platform_thickness`, its mid-plane
  through the attachment points;
- each limb: its base hinge, strut and platform hinge as cylinders of their radii, straight from
  the slider end to the platform point at rigid IK of the pose (the limbs' shape without load);
- each slider: its carriage (`mechanism.analysis.clearance.Carriage`, its top face's middle at the
slider
  end) at the pose's input, on a rail (`Rail`, under the carriage, as long as the travel plus a
  carriage) along the slider direction.

Each part is its own closed body (a hinge enters the disc's rim and the carriage: a CAD user
unions them); the STL holds every body, the STEP file a compound of named solids.
"""

import pathlib
from typing import NamedTuple

import numpy as np

from .. import geometry
from ..core.rotation import euler_to_matrix
from ..design import N_LIMBS, Design
from ..kinematics import platform_points_world, rigid_ik
from .clearance import Carriage


SECTIONS = 96
"""Facets round each cylinder of the STL: an inscribed 96-gon, its area 0.071 % below the
circle's."""


class Rail(NamedTuple):
    """A slider's rail, mm: a size-12 miniature profile rail (12 mm wide, 8 mm high)."""

    width: float = 12.0
    height: float = 8.0


class Part(NamedTuple):
    """One body: "cylinder" (dims (radius, length), along the z axis of its frame) or "box"
    (dims (x, y, z) extents), centred on `origin` with frame axes `x_axis`, `z_axis` (mm)."""

    name: str
    kind: str
    dims: tuple
    origin: np.ndarray
    x_axis: np.ndarray
    z_axis: np.ndarray


def _perpendicular(z):
    x = np.cross([0.0, 0.0, 1.0], z) if abs(z[2]) < 0.9 else np.cross([1.0, 0.0, 0.0], z)
    return x / np.linalg.norm(x)


def _cylinder(name, p0, p1, radius):
    axis = p1 - p0
    length = float(np.linalg.norm(axis))
    z = axis / length
    return Part(name, "cylinder", (float(radius), length), 0.5 * (p0 + p1), _perpendicular(z), z)


def parts(design: Design, pose=None, carriage: Carriage = Carriage(), rail: Rail = Rail()):
    """The bodies (`Part`) of the mechanism at `pose` [mm, rad] (home where None)."""
    pose = np.zeros(6) if pose is None else np.asarray(pose, np.float64)
    if pose.shape != (6,):
        raise ValueError(f"pose must have shape (6,) [mm, rad], got {pose.shape}")
    inputs, real = (np.asarray(x) for x in rigid_ik(design, pose))
    if not np.all(real):
        raise ValueError(f"pose {pose} is out of reach of limbs {np.flatnonzero(~real)}")
    base = np.asarray(geometry.base_points(design))
    a = np.asarray(geometry.slider_directions(design))
    ends = np.asarray(platform_points_world(design, pose))
    centre = np.array([pose[0], pose[1], float(geometry.home_height(design)) + pose[2]])
    rotation = np.asarray(euler_to_matrix(pose[3:]))
    out = [Part("platform", "cylinder", (float(design.platform_radius),
                                         float(design.platform_thickness)),
                centre, rotation[:, 0], rotation[:, 2])]
    lf, ls = float(design.hinge_length), float(design.strut_length)
    total = 2 * lf + ls
    low, high = float(design.stroke_min), float(design.stroke_max)
    for i in range(N_LIMBS):
        start = base[i] + inputs[i] * a[i]
        step = (ends[i] - start) / total
        knots = [start, start + lf * step, start + (lf + ls) * step, ends[i]]
        for k, (label, r) in enumerate((("base_hinge", design.hinge_radius),
                                        ("strut", design.strut_radius),
                                        ("platform_hinge", design.hinge_radius))):
            out.append(_cylinder(f"limb{i}_{label}", knots[k], knots[k + 1], r))
        across = _perpendicular(a[i]) if abs(a[i][2]) < 0.9 else np.cross(a[i], [0.0, 1.0, 0.0])
        up = np.cross(a[i], across)
        out.append(Part(f"carriage{i}", "box", (carriage.length, carriage.width, carriage.height),
                        start - 0.5 * carriage.height * up, a[i], up))
        middle = base[i] + 0.5 * (low + high) * a[i]
        out.append(Part(f"rail{i}", "box", (high - low + carriage.length, rail.width,
                                            rail.height),
                        middle - (carriage.height + 0.5 * rail.height) * up, a[i], up))
    return out


def _transform(part: Part):
    y = np.cross(part.z_axis, part.x_axis)
    t = np.eye(4)
    t[:3, :3] = np.stack([part.x_axis, y, part.z_axis], axis=1)
    t[:3, 3] = part.origin
    return t


def meshes(design: Design, pose=None, carriage: Carriage = Carriage(), rail: Rail = Rail()):
    """{part name: trimesh.Trimesh} of `parts` (cylinders with `SECTIONS` facets)."""
    import trimesh

    out = {}
    for p in parts(design, pose, carriage, rail):
        if p.kind == "cylinder":
            m = trimesh.creation.cylinder(radius=p.dims[0], height=p.dims[1], sections=SECTIONS,
                                          transform=_transform(p))
        else:
            m = trimesh.creation.box(extents=p.dims, transform=_transform(p))
        out[p.name] = m
    return out


def _write_step(body_parts, path):
    try:
        import build123d as bd
    except ImportError as e:
        raise ImportError("STEP export needs build123d (pip install build123d); STL needs only "
                          "trimesh") from e
    solids = []
    for p in body_parts:
        if p.kind == "cylinder":
            solid = bd.Solid.make_cylinder(p.dims[0], p.dims[1],
                                           bd.Plane(origin=tuple(p.origin - 0.5 * p.dims[1]
                                                                 * p.z_axis),
                                                    x_dir=tuple(p.x_axis), z_dir=tuple(p.z_axis)))
        else:
            corner = p.origin - 0.5 * (p.dims[0] * p.x_axis
                                       + p.dims[1] * np.cross(p.z_axis, p.x_axis)
                                       + p.dims[2] * p.z_axis)
            solid = bd.Solid.make_box(*p.dims, bd.Plane(origin=tuple(corner),
                                                        x_dir=tuple(p.x_axis),
                                                        z_dir=tuple(p.z_axis)))
        solid.label = p.name
        solids.append(solid)
    bd.export_step(bd.Compound(children=solids), str(path))


def export_geometry(design: Design, path, pose=None, carriage: Carriage = Carriage(),
                    rail: Rail = Rail()) -> pathlib.Path:
    """Writes the mechanism at `pose` [mm, rad] (home where None) as STL (path ending .stl,
    trimesh) or STEP (.step or .stp, build123d: an optional package), mm; returns the path.

    Raises:
        ValueError: another suffix, a pose of the wrong shape or out of reach.
        ImportError: the package its format needs is missing (named).
    """
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".stl", ".step", ".stp"):
        raise ValueError(f"export_geometry writes .stl or .step files, got {path.name!r}")
    body_parts = parts(design, pose, carriage, rail)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".stl":
        try:
            import trimesh
        except ImportError as e:
            raise ImportError("STL export needs trimesh (pip install trimesh, the geometry "
                              "extra)") from e
        trimesh.util.concatenate(list(meshes(design, pose, carriage, rail).values())).export(path)
    else:
        _write_step(body_parts, path)
    return path
