"""The plotting modules (mechanism.plot, optimize.plot), the section maps and the Newton history:
what is drawn and mapped is what the solves give, at the right places, with units on the axes."""

import matplotlib.path
import numpy as np
import pytest

import mechanism as mech
import mechanism.plot as plot
import optimize.plot as optimize_plot
from mechanism import geometry, kinematics, maps


LOAD = mech.reference.paper_load()   # the paper's 27 N along -z (Section IV), N and N*mm
POSE = mech.pose_from_degrees([1.0, -0.5, 0.5, 0.3, 0.0, 1.0])


@pytest.fixture(scope="module")
def design():
    return mech.paper_design("a")


@pytest.fixture(scope="module")
def solved(design):
    return mech.solve_inverse(design, POSE, load=LOAD)


def test_limb_shapes_end_where_kinematics_puts_them(design, solved):
    shapes = mech.equilibrium.limb_shapes(design, solved)
    n_e = 2 * design.elements_per_hinge + design.elements_per_strut
    assert shapes.nodes.shape == (6, n_e + 1, 3) and shapes.element_stress.shape == (6, n_e)
    # first node: the slider end B_i + s_i a_i; last: the platform point p + R M_i (kinematics)
    ends = (np.asarray(geometry.base_points(design)) + np.asarray(solved.inputs)[:, None]
            * np.asarray(geometry.slider_directions(design)))
    np.testing.assert_allclose(shapes.nodes[:, 0], ends, atol=1e-12)
    top = np.asarray(kinematics.platform_points_world(design, solved.pose))
    np.testing.assert_allclose(shapes.nodes[:, -1], top, atol=1e-9)
    n = design.elements_per_hinge
    hinges = np.stack([shapes.element_stress[:, :n].max(1), shapes.element_stress[:, -n:].max(1)], 1)
    np.testing.assert_allclose(hinges, np.asarray(solved.hinge_stress), rtol=1e-12)


def test_plot_mechanism_magnifies_only_the_bending(design, solved):
    shapes = mech.equilibrium.limb_shapes(design, solved)
    true = plot.plot_mechanism(design, solved, magnify=1.0)
    big = plot.plot_mechanism(design, solved, magnify=50.0)
    segments = [f.axes[0].collections[0]._segments3d for f in (true, big)]
    true_nodes = np.asarray(segments[0]).reshape(6, -1, 2, 3)
    np.testing.assert_allclose(true_nodes[:, :, 0], shapes.nodes[:, :-1], atol=1e-12)
    big_nodes = np.asarray(segments[1]).reshape(6, -1, 2, 3)
    np.testing.assert_allclose(big_nodes[:, 0, 0], shapes.nodes[:, 0], atol=1e-12)   # chord ends
    np.testing.assert_allclose(big_nodes[:, -1, 1], shapes.nodes[:, -1], atol=1e-9)
    assert np.max(np.abs(big_nodes[:, :, 0] - true_nodes[:, :, 0])) > 1e-3          # bent more
    ax = true.axes[0]
    assert "(mm)" in ax.get_xlabel() and "(mm)" in ax.get_zlabel()
    assert any("(MPa)" in a.get_ylabel() for a in true.axes[1:])                    # colour bar
    with pytest.raises(ValueError, match="one equilibrium"):
        plot.plot_mechanism(design, mech.solve_inverse(design, np.stack([POSE, POSE]), load=LOAD))


@pytest.fixture(scope="module")
def correction(design):
    return maps.correction_map(design, "xy", 9, load=LOAD)


def test_correction_map_is_the_inverse_solve_on_the_grid(design, correction):
    m = correction
    assert m.correction.shape == (9, 9) and m.converged
    # the inside mask against the workspace boundary (ray cast, a separate computation): they
    # agree away from the boundary (more than a grid spacing from it)
    u, v = np.meshgrid(m.axis, m.axis, indexing="xy")
    points = np.c_[u.ravel(), v.ravel()]
    polygon = matplotlib.path.Path(m.boundary)
    spacing = m.axis[1] - m.axis[0]
    clearly_in = polygon.contains_points(points, radius=-2 * spacing)
    clearly_out = ~polygon.contains_points(points, radius=2 * spacing)
    inside = m.inside.ravel()
    assert np.all(inside[clearly_in]) and not np.any(inside[clearly_out])
    # [j, i] is at (axis[i], axis[j]): a point off the diagonal, solved on its own
    j, i = np.argwhere(m.inside & (np.arange(9)[:, None] != np.arange(9)[None, :]))[0]
    pose = np.array([m.axis[i], m.axis[j], 0.0, 0.0, 0.0, 0.0])
    eq = mech.solve_inverse(design, pose, load=LOAD)
    assert m.correction[j, i] == pytest.approx(float(np.max(np.abs(eq.corrected))), rel=1e-12)
    assert m.hinge_stress[j, i] == pytest.approx(float(np.max(eq.hinge_stress)), rel=1e-12)
    assert np.all(np.isnan(m.correction[~m.inside])) and np.all(m.result[~m.inside] == -1)
    assert np.all(np.isnan(m.stroke_share))
    fig = plot.plot_section_map(m, "correction", allowable=575.0)
    assert "(um)" in fig.axes[1].get_ylabel() and fig.axes[0].get_xlabel() == "x (mm)"
    with pytest.raises(ValueError, match="no stroke_share"):
        plot.plot_section_map(m, "stroke_share")
    with pytest.raises(ValueError, match="plane"):
        maps.section_grid(design, "xw")


def test_stroke_map_is_the_micro_solve_at_rigid_ik(design):
    m = maps.stroke_map(design, "xz", 7, load=LOAD)
    j, i = np.argwhere(m.inside)[len(np.argwhere(m.inside)) // 3]
    pose = np.array([m.axis[i], 0.0, m.axis[j], 0.0, 0.0, 0.0])
    inputs = np.asarray(mech.rigid_ik(design, pose)[0])
    eq = mech.solve_micro(design, pose, inputs, load=LOAD)
    half = 0.5 * float(design.extension_max - design.extension_min)
    assert m.stroke_share[j, i] == pytest.approx(float(np.max(np.abs(eq.extensions))) / half,
                                                 rel=1e-12)
    assert np.all(np.isnan(m.correction))
    d = m.to_dict()
    assert d["plane"] == "xz" and len(d["stroke_share"]) == 7
    back = np.asarray(d["stroke_share"], float)              # JSON null reads back as NaN
    np.testing.assert_array_equal(np.isnan(back), np.isnan(m.stroke_share))
    assert "NaN" not in __import__("json").dumps(d)


def test_newton_history_converges_quadratically(design):
    # Full Newton (exact tangent every iteration) converges quadratically: the observed order
    # log(r_k+1 / r_k) / log(r_k / r_k-1) is near 2 (here > 1.6) while the residuals stay well
    # above the round-off floor (about 4e-9 N here, so above 1e-6 N).
    exact = mech.SolverConfig(tangent="exact", refresh="always")
    history, result = mech.equilibrium.newton_history(design, "inverse", POSE, load=LOAD,
                                                      config=exact)
    eq = mech.solve_inverse(design, POSE, load=LOAD, config=exact)
    assert result == 0 and history.shape == (int(eq.iterations) + 1,)
    assert history[-1] <= exact.tol and float(eq.residual) <= exact.tol   # both at round-off
    assert history[0] > 1.0 and np.all(np.diff(history) < 0)
    r = history[history > 1e-6]
    assert len(r) >= 3
    orders = np.log(r[2:] / r[1:-1]) / np.log(r[1:-1] / r[:-2])
    assert np.all(orders > 1.6), orders
    fig = plot.plot_newton_history({"inverse": history}, tol=1e-9)
    assert fig.axes[0].get_yscale() == "log" and "(N" in fig.axes[0].get_ylabel()
    with pytest.raises(ValueError, match="mode"):
        mech.equilibrium.newton_history(design, "sideways", POSE)


def test_history_front_deflection_and_sections_are_labelled(design):
    history = [{"step": k, "outer": k // 3, "objective": 1.0 / (k + 1), "max_violation": 0.1 - k,
                "workspace_mm3": 100.0 + k, "smooth_max_correction_mm": 0.02} for k in range(6)]
    fig = optimize_plot.plot_history(history)
    assert len(fig.axes) == 4 and all(ax.get_xlabel() == "step" for ax in fig.axes)
    assert any("(um)" in ax.get_ylabel() for ax in fig.axes)
    with pytest.raises(ValueError, match="empty"):
        optimize_plot.plot_history([])
    rows = [{"workspace_mm3": 200.0, "max_correction_mm": 0.02, "feasible": True},
            {"workspace_mm3": 300.0, "max_correction_mm": 0.05, "feasible": False}]
    fig = optimize_plot.plot_front({"gradient": rows}, {"paper (b)": rows[0]},
                                   {"gradient": rows[:1]})
    ax = fig.axes[0]
    assert "(mm$^3$)" in ax.get_xlabel() and "(um)" in ax.get_ylabel()
    assert {t.get_text() for t in ax.get_legend().get_texts()} >= {"gradient", "paper (b)",
                                                                   "gradient, infeasible"}
    fig = plot.plot_deflection([0.0, 27.0], {"(a) nonlinear": [0.0, -8e-4],
                                             "(a) linear": [0.0, -8e-4]})
    assert "(N)" in fig.axes[0].get_xlabel() and "(um)" in fig.axes[0].get_ylabel()
    fig = plot.plot_sections({"(a)": design})
    assert fig.axes[0].get_xlabel() == "x (mm)" and fig.axes[0].get_legend() is not None
