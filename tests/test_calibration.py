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
    # to 7e-14 mm (measured 3.4e-9; the 1e-9 is below it)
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
