import dataclasses

import numpy as np
import pytest
from helpers import reference_design
from scipy.spatial import ConvexHull, HalfspaceIntersection

import mechanism as mech
from mechanism import workspace as W


@pytest.fixture(scope="module")
def workspaces():
    return {s: W.workspace(reference_design(s)) for s in "ab"}


@pytest.mark.parametrize("layout", "ab")
def test_ray_cast_volume_agrees_with_monte_carlo_count(layout, workspaces):
    # Independent check: plain counting of feasible random points, no star-shape assumption.
    d = reference_design(layout)
    volume = float(W.workspace_volume(d))
    assert volume == pytest.approx(float(workspaces[layout].volume), rel=1e-12)
    mc, std, box = W.workspace_volume_monte_carlo(d, n_samples=1_000_000, seed=3)
    assert std < 0.003 * mc
    assert volume == pytest.approx(mc, rel=0.01)
    # The box held every feasible point it could: its faces are outside the workspace.
    assert np.all(np.asarray(workspaces[layout].extents)[:, 0] > box[:, 0])
    assert np.all(np.asarray(workspaces[layout].extents)[:, 1] < box[:, 1])


def test_structure_b_has_the_larger_workspace(workspaces):
    # Source: the paper, Section IV-A: "structure (b) has a larger workspace than (a) at the same
    # strokes".
    assert float(workspaces["b"].volume) > float(workspaces["a"].volume)


@pytest.mark.parametrize("layout", "ab")
def test_boundary_points_sit_on_a_stroke_limit(layout, workspaces):
    d = reference_design(layout)
    ws = workspaces[layout]
    points = np.asarray(ws.radii)[:, None] * np.asarray(ws.directions)
    s, real = mech.rigid_ik(d, np.concatenate([points, np.zeros_like(points)], axis=1))
    assert np.all(real)
    np.testing.assert_allclose(np.abs(np.asarray(s)).max(axis=1), 5.0, atol=1e-9)


def test_quadrature_converges(workspaces):
    d = reference_design("b")
    fine = float(W.workspace(d, n_theta=96, n_phi=192).volume)
    assert float(workspaces["b"].volume) == pytest.approx(fine, rel=2e-3)


def test_small_strokes_match_the_linearised_polytope():
    # Analytic limit: for strokes |s| <= delta << L the workspace is the polytope |J p| <= delta,
    # J the position columns of the IK Jacobian at home, whose volume scipy's Qhull computes exactly.
    delta = 0.02
    d = dataclasses.replace(reference_design("a"), stroke_min=-delta, stroke_max=delta)
    jac = np.asarray(mech.jacobian(d, np.zeros(6)))[:, :3]
    halfspaces = np.concatenate([np.hstack([jac, -delta * np.ones((6, 1))]),
                                 np.hstack([-jac, -delta * np.ones((6, 1))])])
    polytope = ConvexHull(HalfspaceIntersection(halfspaces, np.zeros(3)).intersections).volume
    volume = float(W.workspace_volume(d, n_theta=96, n_phi=192))
    assert volume == pytest.approx(polytope, rel=5e-3)


def test_home_outside_strokes_raises():
    d = dataclasses.replace(reference_design("a"), stroke_min=1.0, stroke_max=5.0)
    with pytest.raises(ValueError, match="home pose is outside"):
        W.workspace_volume(d)


def test_search_radius_too_small_raises():
    with pytest.raises(ValueError, match="beyond the search radius"):
        W.workspace_volume(reference_design("a"), t_max=1.0)


def test_sections_and_boundary_shapes():
    d = reference_design("a")
    section = W.workspace_section(d, "xz", n_angles=91)
    assert section.shape == (91, 2) and np.all(np.isfinite(section))
    x, y, z = W.workspace_boundary(d, n_theta=9, n_phi=17)
    assert x.shape == y.shape == z.shape == (9, 17)
    with pytest.raises(ValueError, match="plane must be"):
        W.workspace_section(d, "xw")


def test_public_entry_point_uses_design_strokes():
    d = reference_design("a")
    assert float(mech.workspace_volume(d)) == pytest.approx(float(W.workspace(d).volume), rel=1e-14)
    wider = dataclasses.replace(d, stroke_min=-6.0, stroke_max=6.0)
    assert float(mech.workspace_volume(wider)) > float(mech.workspace_volume(d))
