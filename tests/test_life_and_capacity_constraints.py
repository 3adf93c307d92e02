"""The optimiser's optional fatigue-life and payload-capacity constraints
(`Estimator.life_cycles`, `Estimator.capacity_factor`): off by default, and when on, the
region is the fatigue-limited workspace and the capacity constraint is the stress ratio of the
stage positioned under the multiplied load."""

import dataclasses

import numpy as np
import pytest

import mechanism as mech
from mechanism.analysis import fatigue
from optimize import objectives as obj


def test_off_by_default_and_bad_values_refused():
    b = mech.paper_design("b")
    assert float(obj.hinge_allowable(b, obj.LOOP)) == float(mech.design.allowable_stress(b))
    assert "capacity" not in obj.constraint_names(b, obj.BUILDABLE)
    life = dataclasses.replace(obj.LOOP, life_cycles=1e9)
    # 2 S / (1 + S / S_u) with S = 240 (1e9 / 1e8)^b: 311.0 MPa (tests/test_fatigue.py)
    assert float(obj.hinge_allowable(b, life)) == pytest.approx(
        fatigue.peak_for_life(fatigue.C17200_TF00, 1e9), rel=1e-12)
    for field, value in (("life_cycles", 10.0), ("life_cycles", float("inf")),
                         ("life_cycles", -1e9), ("capacity_factor", float("inf")),
                         ("capacity_factor", -3.0), ("capacity_factor", float("nan"))):
        with pytest.raises(ValueError, match=field):
            dataclasses.replace(obj.LOOP, **{field: value})


@pytest.mark.heavy   # 60 s: the measures compile for two estimators
def test_the_life_limited_region_and_the_capacity_constraint():
    """(b) with 1e9 cycles and 3 x its payload: the measured workspace is the fatigue-limited
    one (`fatigue_limited_workspace` at the same rays), smaller than the plain one; the
    capacity constraint is the stress ratio of inverse solves under 81 N at the checking poses,
    solved here apart; the stress constraint is against 311 MPa."""
    b = mech.paper_design("b")
    est = dataclasses.replace(obj.LOOP, life_cycles=1e9, capacity_factor=3.0)
    m, plain = obj.evaluate(b, est), obj.evaluate(b, obj.LOOP)
    fw = fatigue.fatigue_limited_workspace(b, 1e9, n_theta=est.n_theta, n_phi=est.n_phi,
                                           n_samples=est.n_samples, n_refine=est.n_refine)
    assert float(m.workspace) == pytest.approx(float(fw.workspace.volume), rel=1e-9)
    assert float(m.workspace) < float(plain.workspace)
    limits = obj.reference_limits(estimator=est)
    assert limits.allowable == pytest.approx(fw.allowable, rel=1e-12)
    g = np.asarray(obj.constraints(m, limits))
    names = obj.constraint_names(b, est)
    poses = obj.design_checking_poses(b, est)
    eq = mech.solve_inverse(b, poses, 3 * obj.load_wrench(obj.LOAD_N))
    ratio = max(float(np.max(eq.hinge_stress)) / float(mech.design.allowable_stress(b)),
                float(np.max(eq.strut_stress)) / float(mech.design.strut_allowable(b)))
    assert names[-1] == "capacity" and g[-1] == pytest.approx(ratio - 1.0, rel=1e-9)
    assert g[names.index("stress")] == pytest.approx(
        float(m.max_hinge_stress) / fw.allowable - 1.0, rel=1e-12)
