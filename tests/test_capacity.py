"""Load capacity (`mechanism.analysis.capacity`): the stability limit it brackets is where the
modal solve's own UNSTABLE flag switches on (a buckled equilibrium just above it, a stable one
just below), the bracket is as narrow as its grid says, and bad input or a range without a limit
is said so."""

import numpy as np
import pytest

import mechanism as mech
from mechanism import capacity


LOAD = mech.reference.paper_load()      # 27 N along -z: the factor counts payloads
TWIST = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 540.0])   # N*mm: 27 N at 20 mm about z
PUSH = np.array([27.0, 0.0, 0.0, 0.0, 0.0, 0.0])     # N: the payload's weight sideways
MAX_FACTOR, POINTS, ROUNDS = 200.0, 8, 3


@pytest.fixture(scope="module")
def capacities():
    """(b) at home under a growing twist about z and a growing sideways push."""
    b = mech.paper_design("b")
    return b, {name: capacity.critical_load(b, np.zeros(6), d, max_factor=MAX_FACTOR,
                                            points=POINTS, rounds=ROUNDS)
               for name, d in (("twist", TWIST), ("push", PUSH))}


@pytest.mark.slow
@pytest.mark.parametrize("name, kind", [("twist", "bifurcation"), ("push", "limit point")])
def test_the_stability_limit_is_where_the_equilibrium_buckles(capacities, name, kind):
    """Past the twist's stability factor the loaded equilibrium still converges and the modal
    solve flags it UNSTABLE (a negative lowest eigenvalue: a buckled, bifurcated equilibrium);
    past the push's no equilibrium converges (a limit point). At each bracket's lower end the
    equilibrium converges and is stable. The bracket is no wider than its grid:
    max_factor / points^rounds."""
    b, caps = capacities
    cap, direction = caps[name], {"twist": TWIST, "push": PUSH}[name]
    assert cap.result == 0 and cap.limit == kind
    low, high = cap.bracket[0]
    assert 0 < low < high <= MAX_FACTOR and low == cap.stability_factor
    assert high - low <= MAX_FACTOR / POINTS ** ROUNDS * (1 + 1e-12)
    eq = mech.solve_forward(b, np.zeros((2, 6)), np.outer([low, high], direction))
    modes = mech.modes_at(b, eq, n_modes=1)
    converged, result = np.asarray(eq.converged), np.asarray(modes.result)
    lowest = np.asarray(modes.frequencies_hz)[:, 0]
    assert converged[0] and not result[0] & mech.Result.UNSTABLE and lowest[0] > 0
    if kind == "bifurcation":
        assert converged[1] and result[1] & mech.Result.UNSTABLE and lowest[1] < 0
    else:
        assert not converged[1]
    assert np.all(np.isfinite(cap.mode)) and np.max(np.abs(cap.mode)) > 0


@pytest.mark.slow
@pytest.mark.parametrize("name", ["twist", "push"])
def test_the_first_limit_governs_and_its_stresses_are_reported(capacities, name):
    cap = capacities[1][name]
    both = [f for f in (cap.stability_factor, cap.yield_factor) if np.isfinite(f)]
    assert cap.factor == min(both)
    assert cap.governing == ("stability" if cap.factor == cap.stability_factor else "yield")
    # at the factor reported the stresses hold (it is the bracket's lower end), and one step of
    # the yield bracket above it they do not
    assert np.all(cap.stress_ratio <= 1.0) and np.all(cap.stress_ratio > 0)
    if cap.governing == "yield":
        b = capacities[0]
        eq = mech.solve_forward(b, np.zeros(6), cap.bracket[1, 1] * {"twist": TWIST,
                                                                      "push": PUSH}[name])
        assert float(np.max(eq.hinge_stress)) > float(mech.design.allowable_stress(b)) or \
            float(np.max(eq.strut_stress)) > float(mech.design.strut_allowable(b))


def test_no_limit_within_the_range_is_said_so_never_a_number():
    b = mech.paper_design("b")
    cap = capacity.critical_load(b, np.zeros(6), LOAD, max_factor=0.5, points=2, rounds=1)
    assert cap.result & mech.Result.NOT_BRACKETED
    assert np.isnan(cap.factor) and cap.governing == "none"
    assert np.isnan(cap.stability_factor) and np.isnan(cap.yield_factor)
    assert "range" in mech.describe(cap.result)


def test_bad_capacity_input_is_refused():
    b = mech.paper_design("b")
    with pytest.raises(ValueError, match="direction"):
        capacity.critical_load(b, np.zeros(6), np.zeros(6))
    with pytest.raises(ValueError, match="direction"):
        capacity.critical_load(b, np.zeros(6), [0, 0, -1.0])
    with pytest.raises(ValueError, match="inputs"):
        capacity.critical_load(b, [0.0, np.nan, 0, 0, 0, 0], LOAD)
    with pytest.raises(ValueError, match="max_factor"):
        capacity.critical_load(b, np.zeros(6), LOAD, max_factor=0.0)
    with pytest.raises(ValueError, match="points"):
        capacity.critical_load(b, np.zeros(6), LOAD, points=1)
    with pytest.raises(ValueError, match="direction"):       # before any solve
        capacity.payload_capacity(b, np.zeros((1, 6)), np.zeros(6))


def test_a_pose_unstable_unloaded_has_no_capacity(monkeypatch):
    """Where one pose's unloaded mechanism is not stable (`critical_load`'s UNSTABLE, its factor
    NaN), the least capacity is 0 there, not the least of the other poses: the capacity of a
    real run with that pose's result marked so."""
    b = mech.paper_design("b")
    real = capacity.critical_load(b, np.zeros((2, 6)), LOAD, max_factor=400.0, points=4,
                                  rounds=1)
    assert np.all(np.isfinite(real.factor))
    marked = real._replace(factor=np.array([real.factor[0], np.nan]),
                           result=np.array([0, int(mech.Result.UNSTABLE)]))
    monkeypatch.setattr(capacity, "critical_load", lambda *args, **kw: marked)
    pc = capacity.payload_capacity(b, np.zeros((2, 6)))
    assert pc.factor == 0.0 and pc.index == 1 and pc.governing == "stability"


@pytest.mark.slow
def test_payload_capacity_is_the_least_over_the_poses():
    """The stage positioned at home and at three poses about it, each carrying the paper's
    payload, then loaded further: the least factor and its pose are those of the poses' own
    capacities, and home (straight hinges: none of the allowable spent on the motion) carries
    the most."""
    b = mech.paper_design("b")
    poses = np.concatenate([np.zeros((1, 6)), mech.workspace.random_poses(b, 3, 0, 1.0, 0.003)])
    pc = capacity.payload_capacity(b, poses, max_factor=400.0, points=8, rounds=2)
    per = pc.per_pose.factor
    assert np.all(np.isfinite(per)) and pc.factor == np.min(per)
    assert pc.index == int(np.argmin(per)) and np.array_equal(pc.pose, poses[pc.index])
    assert pc.governing == pc.per_pose.governing[pc.index]
    assert per[0] > np.max(per[1:])
    with pytest.raises(ValueError, match="pose 1"):
        capacity.payload_capacity(b, np.array([np.zeros(6), [40.0, 0, 0, 0, 0, 0]]))


@pytest.mark.slow
@pytest.mark.heavy   # 50-100 s: the map's programs compile
def test_the_capacity_map_holds_each_points_capacity(tmp_path):
    """A 5 x 5 capacity map of (b) over z = 0: each reachable point's value is its own
    `critical_load` (the same inputs, the same grid); outside the section NaN; it draws, and a
    map without capacities says so."""
    from mechanism import maps, plot

    b = mech.paper_design("b")
    m = maps.capacity_map(b, "xy", 5, max_factor=400.0, points=4, rounds=2)
    assert m.capacity.shape == (5, 5) and np.all(np.isnan(m.capacity[~m.inside]))
    j, i = np.argwhere(m.inside & np.isfinite(m.capacity))[0]
    pose = np.zeros(6)
    pose[:2] = m.axis[i], m.axis[j]
    inputs = np.asarray(mech.solve_inverse(b, pose, LOAD).inputs)
    alone = capacity.critical_load(b, inputs, LOAD, 400.0, 4, 2)
    assert m.capacity[j, i] == pytest.approx(float(alone.factor), rel=1e-9)
    assert json_ready(m.to_dict()["capacity_factor"])
    plot.plot_section_map(m, "capacity").savefig(tmp_path / "capacity.png")
    assert (tmp_path / "capacity.png").stat().st_size > 10_000
    with pytest.raises(ValueError, match="no capacity"):
        plot.plot_section_map(maps.correction_map(b, "xy", 3), "capacity")


def json_ready(grid):
    return all(v is None or np.isfinite(v) for row in grid for v in row)


@pytest.mark.heavy   # 50 s: the values, the gradient and two more values compile and solve
def test_the_yield_factor_is_differentiable_and_its_gradient_is_the_finite_difference():
    """(b) twisted at home: `yield_factor` from the bracket's lower end converges inside the
    bracket, and its derivative by the hinge radius (implicit: through the last Newton step)
    equals central differences of the factor itself. The bound: each factor converged to a
    step of 1e-9 of it, which over 2h = 2e-5 mm allows about 1e-9 * 26 / 2e-5 = 1.3e-3 of a
    derivative near 49 per mm, 3e-5 of it (1e-4 asserted); central differences' own truncation
    (h / r)^2 ~ 1e-10."""
    import dataclasses

    import jax

    b = mech.paper_design("b")
    cap = capacity.critical_load(b, np.zeros(6), TWIST, max_factor=MAX_FACTOR, points=POINTS,
                                 rounds=ROUNDS)
    low, high = cap.bracket[1]
    t, ok = capacity.yield_factor(b, np.zeros(6), TWIST, low)
    assert bool(ok) and low <= float(t) <= high
    grad = jax.grad(lambda d: capacity.yield_factor(d, np.zeros(6), TWIST, low)[0])(b)
    h = 1e-5
    plus, minus = (float(capacity.yield_factor(dataclasses.replace(
        b, hinge_radius=b.hinge_radius + s * h), np.zeros(6), TWIST, low)[0]) for s in (1, -1))
    assert float(grad.hinge_radius) == pytest.approx((plus - minus) / (2 * h), rel=1e-4)
    with pytest.raises(ValueError, match="start"):
        capacity.yield_factor(b, np.zeros(6), TWIST, 0.0)


@pytest.mark.heavy   # 90 s: modal solves under the values, the gradient and two more values
def test_the_bifurcation_factor_is_differentiable_through_the_eigenvalue():
    """(b) twisted at home: `stability_factor` (Newton on the lowest eigenvalue from the
    bracket's lower end) lands inside `critical_load`'s stability bracket, where the modal
    solve's UNSTABLE flag switches on, and its derivative by the hinge radius equals central
    differences of the factor (the bound as for the yield factor's: the Newton tolerance 1e-9
    over 2h)."""
    import dataclasses

    import jax

    b = mech.paper_design("b")
    cap = capacity.critical_load(b, np.zeros(6), TWIST, max_factor=MAX_FACTOR, points=POINTS,
                                 rounds=ROUNDS)
    low, high = cap.bracket[0]
    t, ok = capacity.stability_factor(b, np.zeros(6), TWIST, low)
    assert bool(ok) and low <= float(t) <= high
    grad = jax.grad(lambda d: capacity.stability_factor(d, np.zeros(6), TWIST, low)[0])(b)
    h = 1e-5
    plus, minus = (float(capacity.stability_factor(dataclasses.replace(
        b, hinge_radius=b.hinge_radius + s * h), np.zeros(6), TWIST, low)[0]) for s in (1, -1))
    assert float(grad.hinge_radius) == pytest.approx((plus - minus) / (2 * h), rel=1e-4)
