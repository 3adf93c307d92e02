"""The design explorer's update without a browser (optimize.explorer): new control values in,
what it computes and draws out."""

import numpy as np
import pytest
from helpers import need_package

import mechanism as mech
from mechanism import geometry
from optimize import explorer as ex_mod


GRID = 5     # 25 grid points: the map's wiring, not its resolution


@pytest.fixture(scope="module")
def explorer():
    return ex_mod.Explorer(grid=GRID)


def test_controls_reproduce_the_paper_layouts():
    # mechanism/geometry.py (decoded from the paper): (b) radial sliders, psi = 0; (a) rails at
    # 60, 240, 180, 0, -60, 120 deg, which are 55 deg either side of the radial direction of
    # attachment points at alpha = 50 deg.
    a, b = mech.paper_design("a"), mech.paper_design("b")
    ca, cb = ex_mod.controls_of(a), ex_mod.controls_of(b)
    assert ca["psi_0"] == pytest.approx(-55.0, abs=1e-9) and ca["psi_1"] == pytest.approx(55.0)
    assert cb["psi_0"] == pytest.approx(0.0, abs=1e-9) and cb["psi_1"] == pytest.approx(0.0, abs=1e-9)
    assert ca["alpha"] == pytest.approx(50.0) and ca["tilt_0"] == 0.0
    made = ex_mod.design_from_controls(b, ca)
    directions = np.asarray(geometry.slider_directions(made))
    rails = np.radians([60, 240, 180, 0, -60, 120])
    np.testing.assert_allclose(directions[:, :2], np.c_[np.cos(rails), np.sin(rails)], atol=1e-12)
    ranges = ex_mod.control_ranges()
    for controls in (ca, cb):          # both paper designs lie within the explorer's ranges
        assert all(lo <= controls[k] <= hi for k, (lo, hi, _) in ranges.items()), controls


def test_update_computes_and_draws(explorer):
    thin = explorer.update(hinge_radius=0.8)
    thick = explorer.update(hinge_radius=1.2)
    for r in (thin, thick):
        assert r["valid"] and r["violated"] == [] and np.isfinite(r["max_correction_um"])
    assert float(thick["design"].hinge_radius) == 1.2 and explorer.values["hinge_radius"] == 1.2
    # Motion-driven bending: at the same pose a hinge r times thicker is bent to about the same
    # curvature, so its surface stress sigma = E r kappa grows with the radius.
    assert thick["peak_hinge_stress_mpa"] > thin["peak_hinge_stress_mpa"]
    # What it draws: the four panels with units, and the stress bars are the pose's solve.
    fig = explorer.figure
    titles = [ax.get_title() for ax in fig.axes]
    assert any("Workspace section" in t for t in titles)
    assert any("Hinge stresses" in t for t in titles)
    assert any("corrected value" in t for t in titles)
    labels = [ax.get_xlabel() + ax.get_ylabel() for ax in fig.axes]
    assert sum("(mm)" in s for s in labels) >= 3 and any("(MPa)" in s for s in labels)
    eq = mech.solve_inverse(thick["design"], explorer.pose, load=explorer.load)
    bars = fig.axes[[i for i, t in enumerate(titles) if "Hinge stresses" in t][0]].patches
    np.testing.assert_allclose(sorted(p.get_height() for p in bars),
                               sorted(np.asarray(eq.hinge_stress).ravel()), rtol=1e-12)
    assert thick["peak_hinge_stress_mpa"] == pytest.approx(float(np.max(eq.hinge_stress)))
    assert explorer.png.startswith(b"\x89PNG") and thick["draw_seconds"] > 0


def test_update_reports_a_bad_design_instead_of_drawing_it(explorer):
    r = explorer.update(hinge_radius=-0.5)
    assert not r["valid"] and "hinge_radius" in r["error"]
    assert any("invalid design" in t.get_text() for t in explorer.figure.texts)
    with pytest.raises(ValueError, match="unknown controls"):
        explorer.update(hinge_width=1.0)
    explorer.update(hinge_radius=0.9)       # back to (b)'s


def test_widget_sliders_call_update(explorer):
    need_package("ipywidgets")
    need_package("IPython")
    box = explorer.widget()
    sliders = {s.description.split(" ")[0]: s for s in box.children[0].children}
    assert set(sliders) == set(ex_mod.CONTROLS)
    sliders["alpha"].value = 55.0                  # what releasing the slider does
    assert explorer.values["alpha"] == 55.0 and explorer.last["valid"]
    assert float(explorer.last["design"].alpha) == pytest.approx(np.radians(55.0))
    assert "computed in" in box.children[1].value
