"""Calibration from measured poses: measurement files, the fit (its own data recovered), the
unidentifiable combinations predicted in closed form, and the choice of poses."""

import json

import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import calibration as cal, design as design_mod, measurements as ms


LOAD = mech.reference.paper_load()   # the paper's 27 N along -z (Section IV), N and N*mm


def _drawn():
    return mech.paper_design("a")


def _machine(seed=3, compliance=False):
    """A machine with errors of the tolerance table's size in every geometric group."""
    d = _drawn()
    rng = np.random.default_rng(seed)
    scale = cal.PARAMETERS["slider_angles"].scale
    built = design_mod.with_errors(
        d, base_point_errors=jnp.asarray(rng.uniform(-0.01, 0.01, (6, 3))),
        platform_point_errors=jnp.asarray(rng.uniform(-0.01, 0.01, (6, 3))),
        limb_length_errors=jnp.asarray(rng.uniform(-0.02, 0.02, 6)))
    values = {"slider_angles": d.slider_angles + rng.uniform(-scale, scale, 6),
              "slider_tilts": d.slider_tilts + rng.uniform(-scale, scale, 6)}
    if compliance:
        values["hinge_radius"] = d.hinge_radius + 0.003
    return design_mod.with_leaves(built, values)


def _truth(built, free):
    d = _drawn()
    parts = {"base_point_errors": built.base_point_errors,
             "platform_point_errors": built.platform_point_errors,
             "limb_length_errors": built.limb_length_errors,
             "slider_angles": built.slider_angles - d.slider_angles,
             "slider_tilts": built.slider_tilts - d.slider_tilts,
             "hinge_radius": built.hinge_radius - d.hinge_radius}
    return np.concatenate([np.ravel(np.asarray(parts[f])) for f in free])


def _poses(n, seed=0):
    return mech.workspace.random_poses(_drawn(), n, seed, max_translation=1.5,
                                       max_rotation=0.01)


# --- measurement files ---------------------------------------------------------------------

def test_measurement_files_round_trip(tmp_path):
    data = ms.measurements(np.arange(12.0).reshape(2, 6) * 0.1, np.ones((2, 6)) * 1e-3, LOAD,
                           position_std=[2e-5, 3e-5])
    back = ms.load_measurements(ms.save_measurements(data, tmp_path / "m.json"))
    for a, b in zip(back, data, strict=True):
        np.testing.assert_array_equal(a, b, strict=True)
    assert back.rotation_std.tolist() == [ms.DEFAULT_ROTATION_STD] * 2


@pytest.mark.parametrize("edit, message", [
    (lambda d: d["poses"]["value"][1].__setitem__(2, float("nan")), "poses holds non-finite"),
    (lambda d: d["inputs"]["value"].pop(), "inputs has 1 samples but poses has 2"),
    (lambda d: d["inputs"].update(unit="m"), "inputs is in 'mm', got unit 'm'"),
    (lambda d: d.pop("load"), r"missing fields \['load'\]"),
    (lambda d: d.update(extra=1), r"unknown fields \['extra'\]"),
    (lambda d: d["position_std"].update(value=[1e-5, -1.0]), "position_std must be positive"),
    (lambda d: d["poses"].update(value=[[0.0] * 5] * 2), r"poses must have shape \(n, 6\)"),
    (lambda d: d.update(hexaflex_measurements=2), "format version 2"),
])
def test_bad_measurement_files_name_the_field(tmp_path, edit, message):
    path = ms.save_measurements(ms.measurements(np.zeros((2, 6)), np.zeros((2, 6)), LOAD),
                                tmp_path / "m.json")
    raw = json.loads(path.read_text())
    edit(raw)
    path.write_text(json.dumps(raw))
    with pytest.raises(ValueError, match=message):
        ms.load_measurements(path)


def test_poses_in_degrees_are_read(tmp_path):
    path = tmp_path / "deg.json"
    path.write_text(json.dumps({"hexaflex_measurements": 1,
                                "load": {"value": [0] * 6, "unit": "N, N*mm"},
                                "inputs": {"value": [[0] * 6], "unit": "mm"},
                                "poses": {"value": [[1, 2, 3, 90, 0, 180]], "unit": "mm, deg"}}))
    np.testing.assert_allclose(ms.load_measurements(path).poses,
                               [[1, 2, 3, np.pi / 2, 0, np.pi]], rtol=1e-15)


# --- the fit --------------------------------------------------------------------------------

def test_bad_calibration_input_is_refused():
    d = _drawn()
    poses = _poses(3)
    inputs = np.asarray(mech.rigid_ik(d, poses)[0])
    data = ms.measurements(inputs, poses)
    with pytest.raises(ValueError, match="beyond the strokes"):
        cal.calibrate(d, data._replace(inputs=inputs + np.array([6.0, 0, 0, 0, 0, 0])))
    with pytest.raises(ValueError, match="out of the design's reach"):
        cal.calibrate(d, data._replace(poses=poses + np.array([0, 0, 80.0, 0, 0, 0])))
    with pytest.raises(ValueError, match="free must name"):
        cal.calibrate(d, data, free=("base_point_errors", "wheel_radius"))
    with pytest.raises(ValueError, match="model must be"):
        cal.calibrate(d, data, model="elastic")
    with pytest.raises(ValueError, match="Measurements"):
        cal.calibrate(d, (inputs, poses))


CANDIDATES = 300   # random poses within the strokes, +-1.5 mm, +-0.01 rad


@pytest.fixture(scope="module")
def rigid_fit():
    """The rigid model calibrating its own noise-free data: 24 D-optimal poses, 54 parameters."""
    built = _machine()
    poses = cal.calibration_poses(_drawn(), 24, candidates=_poses(CANDIDATES, seed=2),
                                  model="rigid").poses
    inputs = np.asarray(mech.rigid_ik(built, poses)[0])
    measured = ms.measurements(inputs, np.asarray(
        mech.rigid_fk(built, inputs, config=cal.RIGID_CONFIG).pose))
    return built, measured, cal.calibrate(_drawn(), measured, model="rigid")


def test_the_rigid_model_recovers_its_own_machine(rigid_fit):
    built, _, fit = rigid_fit
    assert fit.converged and fit.result == 0, fit.summary()
    assert fit.free == cal.GEOMETRIC and len(fit.names) == 54
    scales = cal.PARAMETERS
    error = (fit.values - _truth(built, fit.free)) / np.concatenate(
        [np.full(int(np.prod(scales[f].shape)), scales[f].scale) for f in fit.free])
    # of the parameters' tolerances (1e-10 mm): float64's floor here, the loop closures holding
    # to 7e-14 mm (measured 3.4e-9; 1e-9 is below that floor)
    assert np.max(np.abs(error)) < 1e-8
    assert fit.rms_nm < 1e-3 and fit.rms_urad < 1e-4
    assert fit.unidentifiable == ()
    assert np.all(np.isfinite(fit.standard_deviations)) and np.all(fit.standard_deviations > 0)
    # the identified design itself reproduces the machine's poses
    np.testing.assert_allclose(np.asarray(mech.rigid_fk(fit.design, rigid_fit[1].inputs).pose),
                               rigid_fit[1].poses, atol=1e-11)


def test_the_unidentifiable_combinations_are_the_predicted_ones(rigid_fit):
    """Freeing the slider offsets beside the base points: exactly six combinations, one per
    limb, o_i against B_i's error along a_i (closed form, `null_space_of_offsets`)."""
    _, measured, _ = rigid_fit
    free = cal.GEOMETRIC + ("slider_offsets",)
    fit = cal.calibrate(_drawn(), measured, free=free, model="rigid")
    assert fit.result & mech.Result.UNIDENTIFIABLE
    assert len(fit.unidentifiable) == 6 and fit.null_space.shape == (6, 60)
    predicted = cal.null_space_of_offsets(fit.design, free)     # its slider directions a_i
    q_fit = np.linalg.qr(fit.null_space.T)[0]
    q_pred = np.linalg.qr(predicted.T)[0]
    cosines = np.linalg.svd(q_fit.T @ q_pred, compute_uv=False)   # of the principal angles
    np.testing.assert_allclose(cosines, 1.0, atol=1e-8)
    assert all("slider_offsets" in c and "base_point_errors" in c for c in fit.unidentifiable)
    assert fit.singular_values[-7] > 1e3 * cal.UNIDENTIFIABLE_RTOL * fit.singular_values[0]
    assert np.isnan(fit.standard_deviations[fit.names.index("slider_offsets[0]")])


@pytest.mark.heavy
def test_the_compliant_model_recovers_its_own_machine():
    """The compliant model (the forward solve under the paper's load) calibrating its own
    noise-free data: geometry and the hinge radius recovered to 5e-8 of their tolerances (5e-10
    mm; measured 1.6e-8: the forward solves' force residuals stop near 1e-8 N, round-off,
    `calibration.COMPLIANT_CONFIG`, a floor above the rigid fit's)."""
    built = _machine(compliance=True)
    poses = cal.calibration_poses(_drawn(), 24, candidates=_poses(CANDIDATES, seed=2),
                                  load=LOAD).poses
    inputs = np.asarray(mech.solve_inverse(built, poses, load=LOAD).inputs)
    measured = ms.measurements(inputs, np.asarray(mech.solve_forward(
        built, inputs, LOAD, config=cal.COMPLIANT_CONFIG).pose),
                               LOAD)
    fit = cal.calibrate(_drawn(), measured)
    assert fit.converged, fit.summary()
    scales = cal.PARAMETERS
    error = (fit.values - _truth(built, fit.free)) / np.concatenate(
        [np.full(int(np.prod(scales[f].shape)), scales[f].scale) for f in fit.free])
    assert np.max(np.abs(error)) < 5e-8
    assert fit.unidentifiable == ()


# --- which poses -----------------------------------------------------------------------------

def test_d_optimal_poses_predict_held_out_poses_better_than_random_ones():
    """The expected squared prediction error (noise propagated through the fit, linearised) at
    80 held-out poses: n = 12 D-optimal poses against 30 draws of 12 random candidates."""
    d = _drawn()
    candidates = _poses(CANDIDATES, seed=5)
    held_out = _poses(80, seed=6)
    chosen = cal.calibration_poses(d, 12, candidates=candidates, model="rigid")
    assert len(set(chosen.index.tolist())) == 12
    rows, _ = cal.identification_rows(d, candidates, model="rigid")
    test_rows = cal.identification_rows(d, held_out, model="rigid")[0].reshape(-1, 54)

    def prediction_error(index):
        j = rows[index].reshape(-1, 54)
        cov = np.linalg.pinv(j.T @ j)
        return np.mean(np.einsum("ip,pq,iq->i", test_rows, cov, test_rows))

    ours = prediction_error(chosen.index)
    rng = np.random.default_rng(0)
    random = [prediction_error(rng.choice(CANDIDATES, 12, replace=False)) for _ in range(30)]
    assert ours < min(random)
    assert ours < 0.5 * np.median(random)


# --- bench frames, per-hinge compliance, model selection, a bench of another code ----------

def test_the_frames_null_space_is_the_predicted_one():
    """The bench frames against the base and platform points: the 12 combinations of
    `frame_null_space` (closed form) are exact null directions of the rigid identification
    Jacobian (to round-off, 1e-12 of its largest singular value) and they are all of them (the
    Jacobian's rank is p - 12); under the paper's 27 N the compliant Jacobian tells them apart by
    less than 1e-4 of its largest singular value (the load's direction and arm, first order in
    the 1e-3 rad and 0.1 mm scales), and the common translations of the base exactly not at
    all (a dead load is translation invariant)."""
    poses = mech.workspace.random_poses(mech.paper_design("b"), 30, 4, max_translation=2.0,
                                        max_rotation=0.01)
    free = cal.GEOMETRIC + cal.FRAMES
    d = design_mod.with_errors(mech.paper_design("b"))
    null = cal.frame_null_space(d, free)
    assert null.shape == (12, len(cal.component_names(free)))
    for model, bound in (("rigid", 1e-12), ("compliant", 1e-4)):
        rows, _ = cal.identification_rows(d, poses, LOAD if model == "compliant" else None,
                                          free, model, gauge=False)
        jac = rows.reshape(-1, null.shape[1])
        s = np.linalg.svd(jac, compute_uv=False)
        ratios = np.linalg.norm(jac @ null.T, axis=0) / (s[0] * np.linalg.norm(null, axis=1))
        assert np.all(ratios < bound), (model, ratios)
        if model == "rigid":
            assert np.sum(s < 1e-10 * s[0]) == 12
        else:
            translations = [0, 4, 8]      # rows: per axis, base translation first
            assert np.all(ratios[translations] < 1e-12)


def test_frames_from_poses_at_one_orientation_are_flagged_unidentifiable():
    """Every pose at one orientation R_p: the reading's position R_M (c + R_p t_T) + t_M cannot
    tell the target's offset t_T from the instrument's t_M (the positions c still give R_M, and
    the rotations R_M R_p R_T then R_T), so the fit flags UNIDENTIFIABLE and names the three
    combinations of both frames' translations."""
    d = mech.paper_design("b")
    poses = mech.workspace.random_poses(d, 20, 5, max_translation=2.0, max_rotation=0.0)
    data = ms.measurements(np.asarray(mech.rigid_ik(d, poses)[0]), poses)
    fit = cal.calibrate(d, data, cal.FRAMES, model="rigid")
    assert fit.result & int(mech.Result.UNIDENTIFIABLE)
    assert len(fit.unidentifiable) == 3
    for axis, combination in zip("xyz", fit.unidentifiable, strict=True):
        assert f"metrology_frame.{axis} " in combination
        assert f"target_frame.{axis} " in combination
    spread = mech.workspace.random_poses(d, 20, 5, max_translation=2.0, max_rotation=0.01)
    fit = cal.calibrate(d, ms.measurements(np.asarray(mech.rigid_ik(d, spread)[0]), spread),
                        cal.FRAMES, model="rigid")
    assert not fit.result & int(mech.Result.UNIDENTIFIABLE) and not fit.unidentifiable


def test_too_few_samples_are_refused_with_how_many_are_needed():
    d = mech.paper_design("b")
    poses = _poses(8)
    data = ms.measurements(np.asarray(mech.rigid_ik(d, poses)[0]), poses, LOAD)
    with pytest.raises(ValueError, match="measure at least 12 poses"):
        cal.calibrate(d, data, cal.GEOMETRIC + ("hinge_radii", "strut_stiffness"))
    with pytest.raises(ValueError, match="too few for every candidate"):
        cal.select_model(d, data, candidates=(cal.BENCH,), criterion="cv", folds=4)
    with pytest.raises(ValueError, match="criterion"):
        cal.select_model(d, data, criterion="aic")


def test_per_hinge_compliance_matches_opensees():
    """Each hinge at its own radius and each strut's axial stiffness scaled, in the toolkit's
    model with OpenSees' element theory (`PLAIN_COROTATIONAL`) and in OpenSees: the platform
    pose under the paper's load agrees to 1e-6 mm and 1e-7 rad (both solve the same
    discretised equations to their tolerances), and the errors move the pose by far more than
    that (so the check can fail)."""
    from helpers import need_fe_code

    from mechanism import fe

    need_fe_code(fe.opensees_available(), "openseespy (with libblas3/liblapack3)")

    rng = np.random.default_rng(2)
    d = mech.paper_design("b", elements_per_hinge=4)
    built = design_mod.with_errors(d, hinge_radius_errors=rng.uniform(-0.01, 0.01, (6, 2)),
                                   strut_stiffness_errors=rng.uniform(-0.07, 0.0, 6))
    q = np.asarray(mech.rigid_ik(d, mech.pose_from_degrees([[0.5, -0.3, 1, 0.1, 0.2, 0]]))[0])[0]
    ours = np.asarray(mech.solve_forward(built, q, LOAD, model=mech.PLAIN_COROTATIONAL).pose)
    drawn = np.asarray(mech.solve_forward(d, q, LOAD, model=mech.PLAIN_COROTATIONAL).pose)
    theirs = fe.opensees_forward(built, q, LOAD)
    assert theirs.converged
    np.testing.assert_allclose(ours[:3], theirs.pose[:3], atol=1e-6)
    np.testing.assert_allclose(ours[3:], theirs.pose[3:], atol=1e-7)
    assert np.max(np.abs(ours[:3] - drawn[:3])) > 1e-4
