"""Result codes at their thresholds: each bit of `mech.Result` is off at 0.99
and on at 1.01 of the limit it stands for.

The thresholds are computed here, apart from the flagging code: the stroke and PZT limits are the
design's own fields; rigid slider inputs and the limbs' reach come from a closed-form inverse
kinematics written below in numpy from `Design`'s documented conventions (not from
`mechanism.kinematics`); compliant inputs, extensions and stresses are those a solve returns, and
the design's limit is then set to 1/0.99 or 1/1.01 of them (a yield strength to 1.01 or 0.99 of
the peak stress), which changes nothing in the mechanics (checked: the solves with the new
limits return the same numbers). The expected code of every pose in a batch is computed in numpy
from these numbers, and the pose at the threshold is checked by name. Calls are batches of 2 to
8 poses (the library's 8-pose bucket) so that each solve compiles once.
"""

import dataclasses

import numpy as np
import pytest

import mechanism as mech
from mechanism import Result
from mechanism.analysis.workspace import random_poses
from mechanism.core.units import DEG
from mechanism.kinematics import FK_CONFIG


LOAD = mech.reference.paper_load()   # the paper's 27 N along -z (Section IV), N and N*mm
INSIDE, OUTSIDE = 0.99, 1.01


def has(codes, bit):
    return (np.asarray(codes) & int(bit)) != 0


# ---------------------------------------------------------------------------------------------
# Closed-form rigid kinematics in numpy, from the conventions stated in `Design`'s docstring:
# base points B_i = R [-sin t_i, cos t_i, 0], platform points M_i at angle t_i + d_i and radius r,
# t = [a/2, a/2 + b, 180 - b/2, 180 + b/2, -(a/2 + b), -a/2] (b = 120 deg - a), sliders along
# [cos phi cos tau, sin phi cos tau, sin tau], L = 2 l_f + l_s, rotation Rz Ry Rx, and the home
# height z0 = sqrt(L^2 - |B_i - M_i|_xy^2) (equal for every limb of the paper's designs).

def _geometry(d):
    a = float(d.alpha)
    b = np.deg2rad(120.0) - a
    t = np.array([a / 2, a / 2 + b, np.pi - b / 2, np.pi + b / 2, -(a / 2 + b), -a / 2])
    tp = t + np.asarray(d.platform_offsets)
    base = float(d.base_radius) * np.stack([-np.sin(t), np.cos(t), np.zeros(6)], -1)
    plat = float(d.platform_radius) * np.stack([-np.sin(tp), np.cos(tp), np.zeros(6)], -1)
    phi, tau = np.asarray(d.slider_angles), np.asarray(d.slider_tilts)
    axis = np.stack([np.cos(phi) * np.cos(tau), np.sin(phi) * np.cos(tau), np.sin(tau)], -1)
    length = 2 * float(d.hinge_length) + float(d.strut_length)
    gap = np.sum((base - plat)[:, :2] ** 2, axis=1)
    assert np.ptp(gap) < 1e-9 * gap[0]                   # one home height for every limb
    return base, plat, axis, length, np.sqrt(length**2 - gap[0])


def _rotation(rx, ry, rz):
    cx, sx, cy, sy, cz, sz = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry), np.cos(rz), np.sin(rz)
    x = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    z = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    return z @ y @ x


def _limb_vectors(d, pose):
    """w_i = B_i - P_i (mm, (6, 3)), the slider axes and L, for one pose."""
    base, plat, axis, length, z0 = _geometry(d)
    points = np.array([pose[0], pose[1], z0 + pose[2]]) + plat @ _rotation(*pose[3:]).T
    return base - points, axis, length


def rigid_inputs(d, pose):
    """The root of |B_i + s a_i - P_i| = L of smallest |s| (mm, (6,)); NaN where none is real."""
    w, axis, length = _limb_vectors(d, pose)
    b = np.sum(axis * w, axis=1)
    disc = b * b - (np.sum(w * w, axis=1) - length**2)
    with np.errstate(invalid="ignore"):
        roots = -b[:, None] + np.sqrt(disc)[:, None] * np.array([1.0, -1.0])
    return np.take_along_axis(roots, np.argmin(np.abs(roots), axis=1)[:, None], 1)[:, 0]


def reach_ratio(d, pose):
    """Distance of each platform point from its slider's line over L ((6,)): > 1 where the limb
    cannot reach at any slider position."""
    w, axis, length = _limb_vectors(d, pose)
    return np.linalg.norm(w - np.sum(w * axis, axis=1)[:, None] * axis, axis=1) / length


def limb_length_error(d, inputs, pose):
    """| |P_i - B_i - s_i a_i| - L |, max over the limbs (mm): rigid FK's residual."""
    w, axis, length = _limb_vectors(d, pose)
    return np.max(np.abs(np.linalg.norm(w + inputs[:, None] * axis, axis=1) - length))


def stroke_ratio(d, inputs):
    """The largest input over its own limit: max_i of s_i / stroke_max and s_i / stroke_min."""
    s = np.asarray(inputs)
    return np.max(np.maximum(s / float(d.stroke_max), s / float(d.stroke_min)), axis=-1)


def outside(values, low, high):
    """Numpy's verdict: some entry of each row beyond [low, high]."""
    v = np.asarray(values)
    return np.any((v < low) | (v > high), axis=-1)


def bisect(f, lo, hi, target, steps=80):
    """lam in [lo, hi] with f(lam) = target, f(lo) < target < f(hi)."""
    assert f(lo) < target < f(hi)
    for _ in range(steps):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if f(mid) < target else (lo, mid)
    return 0.5 * (lo + hi)


def threshold_poses(ratio, directions, scale_max):
    """For each direction u: the poses lam u with ratio(lam u) = 0.99 and 1.01, (2 n, 6)."""
    return np.array([bisect(lambda lam, u=u: ratio(lam * u), 0.0, scale_max, r) * u
                     for u in directions for r in (INSIDE, OUTSIDE)])


# Pose directions [mm, rad], with some rotation: the first two take an input to stroke_max first,
# the last two to stroke_min (asserted).
DIRECTIONS = np.array([[-0.2, 1.0, -0.3, -0.003, 0.005, 0.002],
                       [0.3, -0.5, -1.0, 0.002, 0.004, -0.003],
                       [1.0, 0.3, 0.1, 0.004, -0.002, 0.006],
                       [-0.6, -0.4, 0.8, -0.004, -0.003, 0.005]])


@pytest.fixture(scope="module")
def design():
    """Structure (b) with strokes -3 .. +4 mm, so that each limit is its own field."""
    return dataclasses.replace(mech.paper_design("b"), stroke_min=-3.0, stroke_max=4.0)


@pytest.fixture(scope="module")
def stroke_poses(design):
    poses = threshold_poses(lambda p: stroke_ratio(design, rigid_inputs(design, p)), DIRECTIONS,
                            20.0)
    inputs = np.array([rigid_inputs(design, p) for p in poses])
    return poses, inputs


def test_rigid_stroke_flags_toggle_at_the_stroke_limits(design, stroke_poses):
    """Reference: rigid inputs from the numpy closed form, limits from the design's fields. At
    0.99 of a limit every input is within the strokes (`within_stroke`) and rigid FK and the
    forward solve at those inputs are not OUTSIDE_STROKE; at 1.01 the limb at its limit is out,
    and both say OUTSIDE_STROKE."""
    poses, inputs = stroke_poses
    np.testing.assert_allclose(stroke_ratio(design, inputs), np.tile([INSIDE, OUTSIDE], 4),
                               rtol=1e-12)
    binding = np.argmax(np.maximum(inputs / float(design.stroke_max),
                                   inputs / float(design.stroke_min)), axis=1)
    sign = np.sign(inputs[np.arange(8), binding])
    assert list(sign) == [1, 1, 1, 1, -1, -1, -1, -1]    # both limits are reached
    ik, real = mech.rigid_ik(design, poses)
    np.testing.assert_allclose(np.asarray(ik), inputs, atol=1e-9)
    assert np.all(np.asarray(real))
    within = np.asarray(mech.within_stroke(design, inputs))
    np.testing.assert_array_equal(within, (inputs >= -3.0) & (inputs <= 4.0))
    assert np.all(within[0::2]) and not np.any(within[1::2][np.arange(4), binding[1::2]])
    fk = mech.rigid_fk(design, inputs)
    forward = mech.solve_forward(design, inputs, LOAD)
    for result in (fk, forward):
        assert np.all(np.asarray(result.converged))
        np.testing.assert_array_equal(has(result.result, Result.OUTSIDE_STROKE),
                                      np.tile([False, True], 4))
    np.testing.assert_allclose(np.asarray(fk.pose), poses, atol=1e-9)  # FK undoes the IK


# ---------------------------------------------------------------------------------------------
# Compliant solves: the returned numbers set the limits.

@pytest.fixture(scope="module")
def paper():
    return mech.paper_design("b")


@pytest.fixture(scope="module")
def poses(paper):
    return random_poses(paper, 8, np.random.default_rng(22), max_translation=2.0,
                        max_rotation=1.0 * DEG)


@pytest.fixture(scope="module")
def inverse(paper, poses):
    eq = mech.solve_inverse(paper, poses, LOAD)
    assert np.all(np.asarray(eq.converged))
    return eq


def limit_cases(values, wide=1e3):
    """Limits (low, high) that put an extreme entry of `values` (n, 6) at 0.99 and at 1.01 of its
    limit, the other limit wide: (low, high, pose, whether it is out) for the largest entry
    against the upper limit, then the most negative against the lower one."""
    hi, lo = int(np.argmax(values.max(1))), int(np.argmin(values.min(1)))
    top, bottom = values[hi].max(), values[lo].min()
    assert top > 0 > bottom
    return [(-wide, top / INSIDE, hi, False), (-wide, top / OUTSIDE, hi, True),
            (bottom / INSIDE, wide, lo, False), (bottom / OUTSIDE, wide, lo, True)]


def test_compliant_stroke_flag_toggles_at_the_compliant_inputs(paper, poses, inverse):
    """Reference: the compliant inputs `solve_inverse` returns, and strokes set to 1/0.99 and
    1/1.01 of the extreme ones; numpy says which poses are out. The pose whose largest input is
    0.99 of stroke_max is in and at 1.01 out; likewise for the most negative against stroke_min."""
    inputs = np.asarray(inverse.inputs)
    for low, high, k, out in limit_cases(inputs):
        d = dataclasses.replace(paper, stroke_min=low, stroke_max=high)
        eq = mech.solve_inverse(d, poses, LOAD)
        np.testing.assert_array_equal(np.asarray(eq.inputs), inputs)  # strokes: no mechanics
        assert np.all(np.asarray(eq.converged))
        flagged = has(eq.result, Result.OUTSIDE_STROKE)
        np.testing.assert_array_equal(flagged, outside(inputs, low, high))
        assert flagged[k] == out


def over_stress(eq, hinge_yield, strut_yield):
    """Numpy's verdict: a hinge above the hinges' yield or a strut above the struts'."""
    return (np.any(np.asarray(eq.hinge_stress) > hinge_yield, axis=(1, 2))
            | np.any(np.asarray(eq.strut_stress) > strut_yield, axis=1))


def with_yields(d, hinge, strut):
    return dataclasses.replace(
        d, hinge_material=dataclasses.replace(d.hinge_material, yield_strength=hinge),
        strut_material=dataclasses.replace(d.strut_material, yield_strength=strut))


def test_over_stress_toggles_at_the_peak_hinge_and_strut_stress(paper, poses, inverse):
    """Reference: the peak hinge and strut von Mises stresses the solve returns, and yield
    strengths set 1 % above and below the largest (1.01 and 0.99 times it). Hinge case: struts
    never yield (inf). Strut case: the hinges' yield 1 % above their peak, so that the strut is
    the element nearest its yield (the paper's struts, 8 mm thick, are far below their own)."""
    hinge = np.asarray(inverse.hinge_stress).max(axis=(1, 2))
    strut = np.asarray(inverse.strut_stress).max(axis=1)
    kh, ks = int(np.argmax(hinge)), int(np.argmax(strut))
    cases = [((OUTSIDE * hinge[kh], np.inf), kh, False),
             ((INSIDE * hinge[kh], np.inf), kh, True),
             ((OUTSIDE * hinge[kh], OUTSIDE * strut[ks]), ks, False),
             ((OUTSIDE * hinge[kh], INSIDE * strut[ks]), ks, True)]
    for (hinge_yield, strut_yield), k, on in cases:
        eq = mech.solve_inverse(with_yields(paper, hinge_yield, strut_yield), poses, LOAD)
        np.testing.assert_array_equal(np.asarray(eq.hinge_stress),
                                      np.asarray(inverse.hinge_stress))
        flagged = has(eq.result, Result.OVER_STRESS)
        np.testing.assert_array_equal(flagged, over_stress(eq, hinge_yield, strut_yield))
        assert flagged[k] == on, (hinge_yield, strut_yield)


# ---------------------------------------------------------------------------------------------
# The PZT stroke.

def test_forward_extension_flag_toggles_at_the_pzt_stroke(paper):
    """Reference: extensions given as 0.99 and 1.01 of `extension_max` and of `extension_min`
    (set to -10 .. +22 um, so that each limit is its own field), on strut 0 and strut 3."""
    d = dataclasses.replace(paper, extension_min=-0.010, extension_max=0.022)
    extensions = np.zeros((8, 6))
    rows = [(j, limit * r) for j in (0, 3) for limit in (0.022, -0.010) for r in (INSIDE, OUTSIDE)]
    for k, (j, value) in enumerate(rows):
        extensions[k, j] = value
    eq = mech.solve_forward(d, np.zeros((8, 6)), LOAD, extensions=extensions)
    assert np.all(np.asarray(eq.converged))
    np.testing.assert_array_equal(np.asarray(eq.extensions), extensions)
    np.testing.assert_array_equal(has(eq.result, Result.OUTSIDE_EXTENSION),
                                  np.tile([False, True], 4))


def test_micro_extension_flag_toggles_at_the_solved_extensions(paper, poses):
    """Reference: the extensions `solve_micro` returns (sliders at rigid IK: the micro stage
    absorbs the compliance), and the PZT limits set to 1/0.99 and 1/1.01 of the extreme ones."""
    inputs = np.asarray(mech.rigid_ik(paper, poses)[0])
    micro = mech.solve_micro(paper, poses, inputs, LOAD)
    ext = np.asarray(micro.extensions)
    for low, high, k, out in limit_cases(ext):
        d = dataclasses.replace(paper, extension_min=low, extension_max=high)
        eq = mech.solve_micro(d, poses, inputs, LOAD)
        np.testing.assert_array_equal(np.asarray(eq.extensions), ext)
        assert np.all(np.asarray(eq.converged))
        flagged = has(eq.result, Result.OUTSIDE_EXTENSION)
        np.testing.assert_array_equal(flagged, outside(ext, low, high))
        assert flagged[k] == out


@pytest.mark.parametrize("macro", mech.macro_micro.MACROS)
def test_macro_micro_stroke_flag_under_each_macro_law(paper, poses, inverse, macro):
    """Reference: the macro law's inputs computed apart (rigid: the numpy closed form; linear:
    rigid IK plus `linear_inverse`'s load correction; compliant: `solve_inverse`), and strokes set
    to 1/0.99 and 1/1.01 of the extreme ones."""
    rigid = np.array([rigid_inputs(paper, p) for p in poses])
    if macro == "rigid":
        inputs = rigid
    elif macro == "linear":
        inputs = rigid + np.asarray(mech.linear_inverse(paper, poses, LOAD)[1]) \
            - np.asarray(mech.linear_inverse(paper, poses)[1])
    else:
        inputs = np.asarray(inverse.inputs)
    for low, high, k, out in limit_cases(inputs):
        d = dataclasses.replace(paper, stroke_min=low, stroke_max=high)
        r = mech.solve_macro_micro(d, poses, LOAD, macro=macro)
        np.testing.assert_allclose(np.asarray(r.inputs), inputs, rtol=0, atol=1e-9)
        assert np.all(np.asarray(r.converged))
        flagged = has(r.result, Result.OUTSIDE_STROKE)
        np.testing.assert_array_equal(flagged, outside(np.asarray(r.inputs), low, high))
        assert flagged[k] == out


# ---------------------------------------------------------------------------------------------
# Reach and the iteration cap.

def test_unreachable_toggles_at_the_reach_limit(paper):
    """Reference: the distance of each platform point from its slider's line against L (numpy):
    at 0.99 of L every limb has a real rigid-IK solution, at 1.01 the farthest has none, and
    `solve_inverse` says UNREACHABLE there (whether or not it converges)."""
    directions = np.array([[0.0, 0.0, 1.0, 0.0, 0.0, 0.0], [0.4, -0.3, 1.0, 0.01, 0.0, 0.02],
                           [1.0, 0.2, 0.0, 0.0, 0.0, 0.0], [-0.3, 1.0, 0.2, 0.0, 0.01, 0.0]])
    ratio = lambda p: reach_ratio(paper, p).max()
    poses = threshold_poses(ratio, directions, 200.0)
    _, real = mech.rigid_ik(paper, poses)
    ratios = np.array([reach_ratio(paper, p) for p in poses])
    np.testing.assert_allclose(ratios.max(axis=1), np.tile([INSIDE, OUTSIDE], 4), rtol=1e-12)
    np.testing.assert_array_equal(np.asarray(real), ratios <= 1.0)
    eq = mech.solve_inverse(paper, poses, LOAD)
    np.testing.assert_array_equal(has(eq.result, Result.UNREACHABLE), np.tile([False, True], 4))


def test_fk_iteration_cap_toggles_at_the_tolerance(design, stroke_poses):
    """MAX_ITERATIONS: rigid FK capped at 2 iterations from home, with the tolerance 1 % above and
    below the residual of the returned pose, computed in numpy (the limbs' length error). The
    verdict of every pose: converged where that residual is at or below tol, else MAX_ITERATIONS."""
    inputs = stroke_poses[1]
    capped = dataclasses.replace(FK_CONFIG, max_iterations=2, tol=1e-300)
    first = mech.rigid_fk(design, inputs, config=capped)
    residual = np.array([limb_length_error(design, s, p)
                         for s, p in zip(inputs, np.asarray(first.pose), strict=True)])
    assert np.all(np.asarray(first.iterations) == 2)
    np.testing.assert_allclose(np.asarray(first.residual), residual, rtol=1e-6)
    k = int(np.argmax(residual))
    for factor, on in ((1 / INSIDE, False), (1 / OUTSIDE, True)):
        tol = float(factor * residual[k])
        fk = mech.rigid_fk(design, inputs, config=dataclasses.replace(capped, tol=tol))
        mine = np.array([limb_length_error(design, s, p)
                         for s, p in zip(inputs, np.asarray(fk.pose), strict=True)])
        flagged = has(fk.result, Result.MAX_ITERATIONS)
        np.testing.assert_array_equal(flagged, mine > tol)
        np.testing.assert_array_equal(np.asarray(fk.converged), mine <= tol)
        assert flagged[k] == on and int(fk.iterations[k]) == 2


# ---------------------------------------------------------------------------------------------
# The stress-limited workspace: its result (solver bits of its solves, NONFINITE where a ray
# found no kinematic exit within t_max), its empty workspace (allowable below the home stress)
# and its per-ray `stress_limited`.

# As `test_optimize`'s stress-limited test, so that one program serves both
WORKSPACE_OPTIONS = {"n_theta": 2, "n_phi": 4, "n_samples": 3, "n_refine": 3}


def feasible(d, position):
    """Every limb in reach and every rigid input within the strokes (numpy)."""
    pose = np.concatenate([position, np.zeros(3)])
    if np.any(reach_ratio(d, pose) > 1.0):
        return False
    s = rigid_inputs(d, pose)
    return bool(np.all((s >= float(d.stroke_min)) & (s <= float(d.stroke_max))))


def kinematic_exit(d, direction, t_max=20.0, n=200):
    """The first infeasible distance along a ray (mm): dense samples, then bisection."""
    ts = t_max * np.arange(1, n + 1) / n
    inside = np.array([feasible(d, t * direction) for t in ts])
    first = int(np.argmin(inside))
    assert not inside[first] and np.all(inside[:first])
    lo, hi = (ts[first - 1] if first else 0.0), ts[first]
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if feasible(d, mid * direction) else (lo, mid)
    return 0.5 * (lo + hi)


@pytest.fixture(scope="module")
def stress_rays(paper):
    """The rays, their kinematic exits (numpy), and the peak hinge stress at the workspace's own
    samples (fractions 1/3, 2/3, 1 of each exit; `solve_inverse`, batches of 8) and at home."""
    free = mech.workspace.stress_limited_workspace(paper, LOAD, np.inf, **WORKSPACE_OPTIONS)
    dirs, t_kin = np.asarray(free.directions), np.asarray(free.kinematic_radii)
    exits = np.array([kinematic_exit(paper, u) for u in dirs])
    np.testing.assert_allclose(t_kin, exits, rtol=1e-9)
    fractions = np.arange(1, 4) / 3
    points = (fractions[None, :] * t_kin[:, None])[..., None] * dirs[:, None, :]
    poses = np.concatenate([points, np.zeros_like(points)], axis=-1).reshape(-1, 6)
    peaks = []
    for batch in (*np.split(poses, 3), np.zeros((2, 6))):
        eq = mech.solve_inverse(paper, batch, LOAD)
        assert np.all(np.asarray(eq.converged))
        peaks.append(np.asarray(eq.hinge_stress).max(axis=(1, 2)))
    samples = np.concatenate(peaks[:3]).reshape(len(dirs), 3)
    return free, exits, samples, float(peaks[3][0])


@pytest.mark.slow
def test_stress_limited_workspace_codes_at_their_thresholds(paper, stress_rays):
    """References, all computed here: the largest kinematic exit of the rays (numpy closed-form
    IK, reach and strokes), the peak hinge stress at home and at the workspace's samples along
    each ray (`solve_inverse`). NONFINITE toggles with t_max at 0.99 / 1.01 of the largest exit;
    the workspace is empty (radii 0) with the allowable at 0.99 of the home stress and not at
    1.01; a ray is stress-limited exactly where one of its samples is above the allowable, set at
    0.99 / 1.01 of the largest and of the smallest ray's peak."""
    free, exits, samples, home = stress_rays
    assert int(free.result) == 0 and bool(free.converged)
    slw = mech.workspace.stress_limited_workspace
    for factor, bit in ((INSIDE, True), (OUTSIDE, False)):
        ws = slw(paper, LOAD, np.inf, t_max=factor * exits.max(), **WORKSPACE_OPTIONS)
        assert bool(ws.converged)
        assert has(ws.result, Result.NONFINITE) == bit
        assert int(ws.result) & ~int(Result.NONFINITE) == 0
    for factor, empty in ((INSIDE, True), (OUTSIDE, False)):
        ws = slw(paper, LOAD, factor * home, **WORKSPACE_OPTIONS)
        assert float(ws.home_stress) == pytest.approx(home, rel=1e-9)
        radii = np.asarray(ws.radii)
        assert np.all(radii == 0.0) if empty else np.all(radii > 0.0)
        assert (float(ws.volume) == 0.0) == empty and int(ws.result) == 0
    ray_peak = samples.max(axis=1)
    for j in (int(np.argmax(ray_peak)), int(np.argmin(ray_peak))):
        for factor, limited in ((INSIDE, True), (OUTSIDE, False)):
            allowable = factor * ray_peak[j]
            ws = slw(paper, LOAD, allowable, **WORKSPACE_OPTIONS)
            flags = np.asarray(ws.stress_limited)
            np.testing.assert_array_equal(flags, ray_peak > allowable)
            assert flags[j] == limited and int(ws.result) == 0 and bool(ws.converged)
            radii, t_kin = np.asarray(ws.radii), np.asarray(ws.kinematic_radii)
            np.testing.assert_array_equal(radii[~flags], t_kin[~flags])
            assert np.all(radii[flags] < t_kin[flags])
