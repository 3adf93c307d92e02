"""The corrected-IK artifact (`mechanism.bench.realtime`): against solve_inverse (the reference for
the fit), its C source against the numpy evaluator (the reference for C), files, region and errors."""

import ctypes
import json
import pathlib
import shutil
import subprocess
import sys

import numpy as np
import pytest
from helpers import reference_design

import mechanism as mech
from mechanism import realtime
from mechanism.bench import realtime_eval


LOAD = mech.reference.paper_load()
# A small region (strokes +-1 mm, orientations +-0.5 deg) so that the fit stays a few seconds.
REGION = realtime.Region(max_rotation=np.radians(0.5), stroke_min=-1.0, stroke_max=1.0)


@pytest.fixture(scope="module")
def cik():
    return realtime.fit(reference_design("b"), LOAD, REGION, bases=((1, 2, 2, 2), (2, 3, 3, 3)),
                        samples=2000, validation=300, seed=1)


@pytest.fixture(scope="module")
def poses(cik):
    return realtime.sample_region(cik, 300, 2)


def test_rigid_part_is_kinematics_rigid_ik(cik, poses):
    ours, real = cik.rigid(poses)
    theirs, real_theirs = mech.rigid_ik(reference_design("b"), poses)
    assert np.all(real) and np.all(np.asarray(real_theirs))
    np.testing.assert_allclose(ours, np.asarray(theirs), rtol=0, atol=1e-12)


def test_held_out_poses_against_solve_inverse(cik, poses):
    eq = mech.solve_inverse(reference_design("b"), poses, LOAD)
    assert np.all(np.asarray(eq.converged))
    reference = np.asarray(eq.inputs)
    ours, status = cik.evaluate(poses)
    assert np.all(status == 0)
    error = np.max(np.abs(ours - reference))
    corrected = np.max(np.abs(np.asarray(eq.corrected)))
    # One polynomial of degree 2 misses the tolerance (~0.2 um), so fit() goes on to 2 x 2 x 2
    # cells of degree 3 (84 terms each); the corrected values are ~1e-2 mm.
    assert cik.info["basis"]["cells"] == 2 and cik.info["basis"]["total"] == 3
    assert cik.info["tried"][0]["validation_max_mm"] > 4e-6
    assert error < 1e-5 and corrected > 1e-3
    one = np.array([cik(p) for p in poses[:20]])
    np.testing.assert_allclose(one, ours[:20], rtol=0, atol=1e-12)


def _compiler():
    return shutil.which("cc") or shutil.which("gcc")


def test_c_source_gives_the_numpy_evaluators_numbers(cik, poses, tmp_path):
    compiler = _compiler()
    if compiler is None:
        pytest.skip("no C compiler (cc or gcc) on PATH")
    cik.write_c(tmp_path / "cik.c")
    subprocess.run([compiler, "-std=c99", "-O2", "-Wall", "-Werror", "-pedantic", "-shared",
                    "-fPIC", str(tmp_path / "cik.c"), "-o", str(tmp_path / "cik.so"), "-lm"],
                   check=True)
    function = ctypes.CDLL(str(tmp_path / "cik.so")).hexaflex_cik
    function.restype = ctypes.c_int
    double6 = ctypes.c_double * 6
    outside = np.array([[0.0, 0.0, 0.0, np.radians(0.6), 0.0, 0.0],    # orientation: 2
                        [50.0, 0.0, 0.0, 0.0, 0.0, 0.0],                 # box: 3
                        [np.nan, 0.0, 0.0, 0.0, 0.0, 0.0]])              # non-finite: 1
    trial = np.concatenate([poses, outside])
    ours, status = cik.evaluate(trial)
    for pose, inputs, code in zip(trial, ours, status, strict=True):
        out = double6()
        assert function(double6(*pose), out) == code
        np.testing.assert_allclose(np.array(out), inputs, rtol=0, atol=1e-12)
    assert list(status[-3:]) == [2, 3, 1]
    assert len(set(cik.cells(poses))) == 8    # every cell exercised
    # A cell without samples is outside the region, in numpy and in C alike.
    # one-pose calls (above) leave the caller's dict as the file makes it: no cache in it
    assert set(cik.arrays) == set(realtime.CorrectedIK.from_json(cik.to_json()).arrays)
    # the constants `prepared` derives once are those computed without them
    plain = {k: v for k, v in cik.arrays.items() if not k.startswith("basis_")}
    assert set(plain) < set(cik.arrays)
    assert np.array_equal(realtime_eval.evaluate(plain, poses)[0], cik.evaluate(poses)[0])
    arrays = dict(cik.arrays)
    arrays["covered"] = np.array(arrays["covered"])
    arrays["covered"][realtime.CorrectedIK(arrays, {}).cells(poses[:1])] = 0
    hole = realtime.CorrectedIK(arrays, cik.info)
    hole.write_c(tmp_path / "hole.c")
    subprocess.run([compiler, "-std=c99", "-O2", "-shared", "-fPIC", str(tmp_path / "hole.c"),
                    "-o", str(tmp_path / "hole.so"), "-lm"], check=True)
    out = double6()
    assert ctypes.CDLL(str(tmp_path / "hole.so")).hexaflex_cik(double6(*poses[0]), out) == 3
    assert hole.evaluate(poses[:1])[1][0] == 3 and hole.evaluate_one(poses[0]) == (None, 3)
    with pytest.raises(ValueError, match="no samples in"):
        hole(poses[0])


def test_save_load_round_trip_and_the_stand_alone_evaluator(cik, poses, tmp_path):
    path = tmp_path / "cik.json"
    cik.save(path)
    data = json.loads(path.read_text())
    assert data["base"]["unit"] == "mm" and data["max_rotation"]["unit"] == "rad"
    again = realtime.load(path)
    assert np.array_equal(again.evaluate(poses)[0], cik.evaluate(poses)[0])
    assert np.array_equal(again(poses[0]), cik(poses[0]))
    cik.write_evaluator(tmp_path / "cik_eval.py")
    code = ("import sys, json, numpy as np, cik_eval\n"
            f"a = cik_eval.load({str(path)!r})\n"
            f"p = np.array(json.loads(sys.stdin.read()))\n"
            "print(json.dumps(cik_eval.evaluate(a, p)[0].tolist()))\n"
            "print(json.dumps([cik_eval.evaluate_one(a, q)[0] for q in p[:10]]))\n"
            "assert not any(m.startswith('mechanism') for m in sys.modules)\n")
    run = subprocess.run([sys.executable, "-c", code], input=json.dumps(poses[:50].tolist()),
                         capture_output=True, text=True, cwd=tmp_path, check=True,
                         env={"PATH": "/usr/bin:/bin"})
    batch, one = (json.loads(line) for line in run.stdout.splitlines())
    assert np.array_equal(np.array(batch), cik.evaluate(poses[:50])[0])
    assert np.array_equal(np.array(one), np.array([cik(p) for p in poses[:10]]))
    # the shipped file is the library's own evaluator module, as it is
    assert (tmp_path / "cik_eval.py").read_text() == pathlib.Path(realtime_eval.__file__).read_text()


def test_outside_the_region_is_flagged_never_extrapolated(cik):
    rng = np.random.default_rng(3)
    box = rng.uniform(cik.arrays["lower"], cik.arrays["upper"], (2000, 6))
    inputs, status = cik.evaluate(box)
    beyond = box[status == 5][0]                  # in the box, a rigid input beyond +-1 mm
    assert np.any(np.abs(cik.rigid(beyond)[0]) > 1.0)
    assert np.all(np.isnan(inputs[status != 0])) and not cik.in_region(beyond)
    with pytest.raises(ValueError, match="beyond the strokes"):
        cik(beyond)
    turned = np.array([0.0, 0.0, 0.0, 0.0, np.radians(0.6), 0.0])
    assert not cik.in_region(turned)
    with pytest.raises(ValueError, match="ry"):
        cik(turned)
    assert cik.evaluate_one(turned) == (None, 2)
    assert cik.in_region(np.zeros(6))


def test_bad_poses_give_clear_errors(cik):
    with pytest.raises(ValueError, match="rz not finite"):
        cik([0.0, 0.0, 0.0, 0.0, 0.0, np.nan])
    with pytest.raises(ValueError, match="shape"):
        cik(np.zeros(5))
    with pytest.raises(ValueError, match="shape"):
        cik.evaluate(np.zeros((3, 7)))
    assert not cik.in_region([np.inf, 0, 0, 0, 0, 0])


def test_regions_the_fit_cannot_cover():
    design = reference_design("b")
    with pytest.raises(ValueError, match="region is empty"):
        realtime.fit(design, LOAD, realtime.Region(max_translation=0.01, stroke_min=1.0,
                                                   stroke_max=2.0), samples=10, validation=5)
    with pytest.raises(ValueError, match="solve_inverse failed"):
        realtime.fit(design, LOAD, REGION, bases=((1, 1, 1, 1),), samples=20, validation=5,
                     config=mech.SolverConfig(max_iterations=1))
    with pytest.raises(ValueError, match="stroke_min"):
        realtime.fit(design, LOAD, realtime.Region(stroke_min=1.0, stroke_max=0.0))


def test_c_source_is_c99_with_libm_only(cik):
    source = cik.c_source()
    includes = [line for line in source.splitlines() if line.startswith("#include")]
    assert includes == ["#include <math.h>"]
    assert "int hexaflex_cik(const double pose[6], double inputs[6])" in source
    # Reentrant: every static double is a constant or a function, none a buffer.
    assert all("(" in line for line in source.splitlines() if line.startswith("static double"))


def _compiled(cik, tmp_path, name, *flags):
    compiler = _compiler()
    if compiler is None:
        pytest.skip("no C compiler (cc or gcc) on PATH")
    cik.write_c(tmp_path / f"{name}.c")
    subprocess.run([compiler, "-std=c99", "-O2", "-Wall", "-Werror", "-pedantic", "-shared",
                    "-fPIC", *flags, str(tmp_path / f"{name}.c"), "-o",
                    str(tmp_path / f"{name}.so"), "-lm"], check=True)
    function = ctypes.CDLL(str(tmp_path / f"{name}.so")).hexaflex_cik
    function.restype = ctypes.c_int
    return function


def test_every_c_branch_gives_the_numpy_evaluators_numbers(cik, tmp_path):
    """The branches the fitted region does not reach, by evaluators of the same coefficients
    with a widened region: the libm sine and cosine (|angles| up to 0.3 rad > 0.25, where the
    series stops), rigid IK without a real root (status 4) and an input beyond the strokes
    (status 5), in C and numpy alike (values to 1e-12 mm, codes equal); and the plain loops
    that compilers without vector extensions take (-DHEXAFLEX_CIK_PLAIN), on the fitted region's
    poses and the widened one's."""
    arrays = dict(cik.arrays)
    wide = dict(arrays, max_rotation=np.full(3, 0.3), stroke_min=-60.0, stroke_max=60.0,
                lower=np.r_[np.full(3, -300.0), np.full(3, -0.3)],
                upper=np.r_[np.full(3, 300.0), np.full(3, 0.3)],
                covered=np.ones_like(arrays["covered"]))
    wide = realtime.CorrectedIK(wide, cik.info)
    assert "#define SERIES 0" in wide.c_source() and "#define SERIES 1" in cik.c_source()
    function = _compiled(wide, tmp_path, "wide")
    rng = np.random.default_rng(4)
    turned = np.c_[rng.uniform(-2, 2, (200, 3)), rng.uniform(-0.3, 0.3, (200, 3))]
    turned = turned[np.max(np.abs(turned[:, 3:]), axis=1) > 0.25]
    far = np.array([[250.0, 0.0, 0.0, 0.0, 0.0, 0.0]])            # no real rigid IK: 4
    narrow = dict(wide.arrays, stroke_min=-0.01, stroke_max=0.01)
    narrow = realtime.CorrectedIK(narrow, cik.info)
    narrow_function = _compiled(narrow, tmp_path, "narrow")
    beyond = np.array([[1.0, 0.0, 0.0, 0.0, 0.0, 0.0]])            # beyond +-0.01 mm: 5
    plain = _compiled(cik, tmp_path, "plain", "-DHEXAFLEX_CIK_PLAIN")
    plain_wide = _compiled(wide, tmp_path, "plain_wide", "-DHEXAFLEX_CIK_PLAIN")
    inside = realtime.sample_region(cik, 50, 9)
    double6 = ctypes.c_double * 6
    for evaluator, c_function, trial in ((wide, function, np.r_[turned, far]),
                                         (narrow, narrow_function, beyond),
                                         (cik, plain, inside),
                                         (wide, plain_wide, np.r_[turned, far])):
        ours, status = evaluator.evaluate(trial)
        for pose, inputs, code in zip(trial, ours, status, strict=True):
            out = double6()
            assert c_function(double6(*pose), out) == code
            np.testing.assert_allclose(np.array(out), inputs, rtol=0, atol=1e-12)
    assert wide.evaluate(turned)[1].tolist() == [0] * len(turned) and len(turned) > 50
    assert wide.evaluate(far)[1][0] == 4 and narrow.evaluate(beyond)[1][0] == 5


def test_every_pose_of_the_region_is_served_up_to_its_edges(cik):
    """The documented region (every rigid input within the strokes, rotations within the cap),
    drawn independently of the fit: 20 000 poses by rejection from a box three times the fitted
    box's span, and each axis's extreme ones pushed to within 1e-9 mm of the region's edge by
    bisection on rigid IK: every one is served (status 0), within 5 nm of `solve_inverse` at
    the edges (the goal; the fit's own error near 1 nm)."""
    arrays = cik.arrays
    design = reference_design("b")
    span = arrays["upper"][:3] - arrays["lower"][:3]
    rng = np.random.default_rng(8)
    found = []
    while sum(len(f) for f in found) < 20_000:
        p = np.c_[rng.uniform(-1.5 * span, 1.5 * span, (100_000, 3)),
                  rng.uniform(-arrays["max_rotation"], arrays["max_rotation"], (100_000, 3))]
        rigid, real = mech.rigid_ik(design, p)
        rigid, real = np.asarray(rigid), np.asarray(real)
        found.append(p[np.all(real & (np.abs(rigid) <= 1.0), axis=1)])
    region = np.concatenate(found)[:20_000]
    assert np.all(cik.evaluate(region)[1] == 0)

    def inside(p):
        rigid, real = mech.rigid_ik(design, p)
        return np.all(np.asarray(real) & (np.abs(np.asarray(rigid)) <= 1.0), axis=1)

    edges = []
    for axis in range(3):
        for sign in (1.0, -1.0):
            start = region[np.argsort(-sign * region[:, axis])[:5]]
            low, high = np.zeros(5), np.full(5, float(span[axis]))
            for _ in range(50):
                mid = 0.5 * (low + high)
                moved = start.copy()
                moved[:, axis] += sign * mid
                ok = inside(moved)
                low, high = np.where(ok, mid, low), np.where(ok, high, mid)
            start[:, axis] += sign * (low - 1e-9)   # inside by 1e-9 mm: two rigid IKs' round-off
            edges.append(start)
    edges = np.concatenate(edges)
    inputs, status = cik.evaluate(edges)
    assert np.all(status == 0)
    exact = np.asarray(mech.solve_inverse(design, edges, LOAD).inputs)
    assert np.max(np.abs(inputs - exact)) < 5e-6


def test_a_calibrated_machine_is_fitted_in_one_call():
    """`fit(calibration)`: the artifact of the identified machine (its as-built geometry: the
    rigid part is rigid IK of the identified design, not of the drawing) in one call."""
    from mechanism import calibration as cal, measurements as ms

    d = reference_design("b")
    rng = np.random.default_rng(5)
    built = mech.design.with_errors(d, base_point_errors=rng.uniform(-0.01, 0.01, (6, 3)))
    poses = mech.workspace.random_poses(d, 12, 3, max_translation=1.0, max_rotation=0.005)
    inputs = np.asarray(mech.rigid_ik(d, poses)[0])
    seen = np.asarray(mech.rigid_fk(built, inputs).pose)
    identified = cal.calibrate(d, ms.measurements(inputs, seen), ("base_point_errors",),
                               model="rigid")
    cik = realtime.fit(identified, LOAD, REGION, bases=((1, 2, 2, 2),), samples=600,
                       validation=100, seed=2)
    np.testing.assert_allclose(cik.arrays["base"], mech.geometry.base_points(identified.design),
                               atol=1e-12)
    np.testing.assert_allclose(cik.arrays["base"], mech.geometry.base_points(built), atol=1e-9)
    pose = realtime.sample_region(cik, 1, 6)[0]
    np.testing.assert_allclose(cik.rigid(pose[None])[0][0],
                               np.asarray(mech.rigid_ik(built, pose[None])[0][0]), atol=1e-9)
