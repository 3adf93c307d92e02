"""The solid model (`mechanism.analysis.export`): the STL re-imported (trimesh) and the STEP file
(build123d, where installed) against the design's own dimensions, computed here by hand."""

import numpy as np
import pytest
from helpers import need_package

import mechanism as mech
from mechanism import export


def _volumes(design, n=None):
    """Exact volumes (mm^3) of the bodies by hand: disc, 12 hinges, 6 struts, 6 carriages
    (25 x 25 x 10) and 6 rails (12 x 8, the travel plus 25 mm long); with n, the cylinders as
    inscribed n-gons (area n/2 sin(2 pi / n) r^2)."""
    area = (lambda r: np.pi * r**2) if n is None else (lambda r: 0.5 * n * np.sin(2 * np.pi / n)
                                                         * r**2)
    r, t = float(design.platform_radius), float(design.platform_thickness)
    rf, lf = float(design.hinge_radius), float(design.hinge_length)
    rs, ls = float(design.strut_radius), float(design.strut_length)
    travel = float(design.stroke_max - design.stroke_min)
    return (area(r) * t + 6 * (2 * area(rf) * lf + area(rs) * ls) + 6 * 25 * 25 * 10
            + 6 * (travel + 25) * 12 * 8)


def test_stl_reimported_matches_the_design(tmp_path):
    """(b) at home: 31 closed bodies; the volume that of the inscribed 96-gons to float32's
    precision (the STL stores float32) and within 0.08 % of the true cylinders'; the platform's
    top at z0 + t/2 = 76.0303 mm, the rails' bottom at -(10 + 8) mm, and the farthest point from
    the axis a rail's outer corner, sqrt((R + 17.5)^2 + 6^2) (radial rails of 35 mm centred on
    the base points)."""
    trimesh = need_package("trimesh")
    b = mech.paper_design("b")
    path = mech.export.export_geometry(b, tmp_path / "b.stl")
    mesh = trimesh.load(path)
    bodies = mesh.split(only_watertight=False)
    assert len(bodies) == 31 and all(body.is_watertight for body in bodies)
    assert abs(mesh.volume / _volumes(b, export.SECTIONS) - 1) < 2e-6
    assert 0 < 1 - mesh.volume / _volumes(b) < 8e-4
    z0 = float(mech.geometry.home_height(b))
    assert abs(mesh.bounds[1, 2] - (z0 + 5.0)) < 1e-4
    assert abs(mesh.bounds[0, 2] + 18.0) < 1e-4
    radial = np.max(np.linalg.norm(mesh.vertices[:, :2], axis=1))
    assert abs(radial - np.hypot(90.0 + 17.5, 6.0)) < 1e-4


def test_stl_at_a_pose_moves_the_platform(tmp_path):
    """At [1, -2, 1.5 mm, 2 deg, -1 deg, 3 deg] the disc's centroid is the pose's centre and its
    axis the rotated z; each limb spans its slider end to its platform point, its length L."""
    need_package("trimesh")
    a = mech.paper_design("a")
    pose = mech.pose_from_degrees([1.0, -2.0, 1.5, 2.0, -1.0, 3.0])
    bodies = export.meshes(a, pose)
    z0 = float(mech.geometry.home_height(a))
    np.testing.assert_allclose(bodies["platform"].center_mass, [1.0, -2.0, z0 + 1.5], atol=1e-9)
    ends = np.asarray(mech.kinematics.platform_points_world(a, pose))
    for i in range(6):
        hinge = bodies[f"limb{i}_platform_hinge"]
        far = np.max(np.linalg.norm(hinge.vertices - ends[i], axis=1))
        assert abs(far - np.hypot(12.0, float(a.hinge_radius))) < 1e-9
        limb = sum(bodies[f"limb{i}_{p}"].volume for p in ("base_hinge", "strut",
                                                           "platform_hinge"))
        n = export.SECTIONS
        assert abs(limb - 0.5 * n * np.sin(2 * np.pi / n) * (0.81 * 24 + 16 * 76)) < 1e-6


def test_step_file_matches_the_design(tmp_path):
    """STEP through build123d (the optional "cad" extra, not installed by CI: this test then
    skips): 31 solids of exactly the design's volume, the same top as the STL's."""
    bd = pytest.importorskip("build123d", reason="build123d (the cad extra) not installed")
    b = mech.paper_design("b")
    shape = bd.import_step(str(export.export_geometry(b, tmp_path / "b.step")))
    assert len(shape.solids()) == 31
    assert abs(shape.volume / _volumes(b) - 1) < 1e-9
    z0 = float(mech.geometry.home_height(b))
    assert abs(shape.bounding_box().max.Z - (z0 + 5.0)) < 1e-6


def test_bad_requests_are_refused(tmp_path):
    b = mech.paper_design("b")
    with pytest.raises(ValueError, match=".stl or .step"):
        export.export_geometry(b, tmp_path / "b.obj")
    with pytest.raises(ValueError, match="shape"):
        export.export_geometry(b, tmp_path / "b.stl", pose=np.zeros(3))
    with pytest.raises(ValueError, match="out of reach"):
        export.export_geometry(b, tmp_path / "b.stl", pose=[0, 0, 60.0, 0, 0, 0])
