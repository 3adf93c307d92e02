"""The as-built error fields of `Design` (base and platform point errors, limb length errors,
slider offsets): zero fields reproduce the drawing's numbers bit for bit, every solve honours
them, and their derivatives match finite differences."""

import dataclasses
import os
import pathlib
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import gradcheck, prbm


LOAD = mech.reference.paper_load()   # the paper's 27 N along -z (Section IV), N and N*mm
GOLDEN = pathlib.Path(__file__).parent / "data" / "drawing_numbers.npz"
POSES = np.array([[0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
                  [1.5, -1.0, 0.8, 0.01, -0.015, 0.02],
                  [-2.0, 1.2, -1.0, -0.012, 0.008, -0.01]])


def _designs():
    # the buildable design the drawing numbers were written for (committed 2026-12-21; the
    # study's design since 2026-12-24 is another, optimize/data/buildable.json)
    return {"a": mech.paper_design("a"),
            "buildable": mech.load_design(pathlib.Path(__file__).parent / "data"
                                          / "buildable_2026-12-21.json")}


def _numbers(design):
    """The numbers the drawing gives, solve by solve."""
    inv = mech.solve_inverse(design, POSES, load=LOAD)
    fwd = mech.solve_forward(design, inv.inputs, load=LOAD)
    micro = mech.solve_micro(design, POSES, inv.inputs + 1e-3, load=LOAD)
    fk = mech.rigid_fk(design, inv.inputs)
    k, _ = mech.platform_stiffness(design, load=LOAD)
    modes = mech.solve_modes(design, np.zeros(6), load=LOAD, n_modes=6)
    lin_inputs, lin_corrected = mech.linear_inverse(design, POSES, load=LOAD)
    pr = prbm.prbm_forward(design, inv.inputs[1], load=LOAD)
    grad = jax.jacobian(lambda r: mech.solve_inverse(
        dataclasses.replace(design, hinge_radius=r), POSES[1],
        load=LOAD).corrected)(design.hinge_radius)
    return {"inverse_inputs": inv.inputs, "inverse_corrected": inv.corrected,
            "inverse_stress": inv.hinge_stress, "inverse_forces": inv.actuator_forces,
            "forward_pose": fwd.pose, "micro_extensions": micro.extensions,
            "rigid_ik": mech.rigid_ik(design, POSES)[0], "rigid_fk": fk.pose,
            "stiffness": k, "frequencies": modes.frequencies_hz, "linear_inputs": lin_inputs,
            "linear_corrected": lin_corrected, "prbm_pose": pr.pose, "d_corrected_d_radius": grad}


def host() -> str:
    """This machine as XLA compiles for it: architecture, CPU model and flags, jaxlib."""
    import hashlib
    import platform
    import re

    import jaxlib

    try:
        cpu = pathlib.Path("/proc/cpuinfo").read_text()
    except OSError:
        cpu = ""
    model = re.search(r"^model name\s*:\s*(.*)$", cpu, re.M)
    flags = re.search(r"^flags\s*:\s*(.*)$", cpu, re.M)
    digest = hashlib.sha256((flags.group(1) if flags else "").encode()).hexdigest()[:12]
    return (f"{platform.machine()} {model.group(1) if model else '?'} flags {digest} "
            f"jaxlib {jaxlib.__version__}")


def test_zero_error_fields_reproduce_the_drawings_numbers_bit_for_bit():
    """Reference: the numbers of the toolkit before the error fields existed (commit 4b60f81,
    written by this test with HEXAFLEX_WRITE_DRAWING_NUMBERS=1 under the suite's XLA flags): a
    regression check, the physics is checked elsewhere. Bits are XLA's for one CPU and jaxlib
    (the file records them, `host`); on another the old code's own bits differ, so there the
    check is to 1e-9 relative, with a warning."""
    got = {f"{name}/{key}": np.asarray(value) for name, design in _designs().items()
           for key, value in _numbers(design).items()}
    if os.environ.get("HEXAFLEX_WRITE_DRAWING_NUMBERS") == "1":
        GOLDEN.parent.mkdir(exist_ok=True)
        np.savez(GOLDEN, _host=np.array(host()), **got)
        pytest.skip(f"wrote {GOLDEN}")
    stored = np.load(GOLDEN)
    assert sorted(set(stored.files) - {"_host"}) == sorted(got)
    same_host = str(stored["_host"]) == host()
    if not same_host:
        warnings.warn(f"drawing numbers written on {stored['_host']}, checked on {host()}: "
                      "to 1e-9 relative, not bit for bit", stacklevel=1)
    for key, value in got.items():
        if same_host:
            np.testing.assert_array_equal(value, stored[key], err_msg=key, strict=True)
        else:
            np.testing.assert_allclose(value, stored[key], rtol=1e-9,
                                       atol=1e-9 * np.abs(stored[key]).max(), err_msg=key)


# ---------------------------------------------------------------------------------------------
# As-built machines: the error fields in every model, against exact identities and FD
# ---------------------------------------------------------------------------------------------

def _drawn():
    return mech.paper_design("a")


def _errors(seed=1):
    """Errors of the tolerance table's size (`tolerance.Tolerances`): +-0.01 mm points and
    offsets, +-0.02 mm lengths."""
    rng = np.random.default_rng(seed)
    return {"base_point_errors": rng.uniform(-0.01, 0.01, (6, 3)),
            "platform_point_errors": rng.uniform(-0.01, 0.01, (6, 3)),
            "limb_length_errors": rng.uniform(-0.02, 0.02, 6),
            "slider_offsets": rng.uniform(-0.01, 0.01, 6)}


def test_error_fields_default_to_zero_and_switch_the_as_built_models_on():
    d = _drawn()
    assert not d.as_built
    for name, shape in mech.design.ERROR_FIELDS.items():
        assert np.asarray(getattr(d, name)).shape == shape
        assert not np.any(np.asarray(getattr(d, name)))
    built = dataclasses.replace(d, **_errors())          # replace copies as_built=False: ignored
    assert built.as_built
    assert dataclasses.replace(d, as_built=True).as_built
    with pytest.raises(ValueError, match="base_point_errors"):
        dataclasses.replace(d, base_point_errors=np.zeros((6, 2)))
    with pytest.raises(ValueError, match="limb_length_errors"):
        dataclasses.replace(d, limb_length_errors=np.full(6, np.nan))
    with pytest.raises(ValueError, match="as_built"):
        mech.stack_designs([d, built])


def test_as_built_models_with_zero_errors_equal_the_drawing():
    d = _drawn()
    z = dataclasses.replace(d, as_built=True)
    for a, b in ((mech.solve_inverse(d, POSES, load=LOAD).inputs,
                  mech.solve_inverse(z, POSES, load=LOAD).inputs),
                 (mech.rigid_ik(d, POSES)[0], mech.rigid_ik(z, POSES)[0])):
        np.testing.assert_allclose(np.asarray(b), np.asarray(a), rtol=0, atol=1e-12)


def test_limbs_are_stress_free_at_the_as_built_home():
    """The convention: unloaded, at the drawing's home inputs, the as-built machine sits at its
    rigid home (`kinematics.as_built_home`) with every limb straight and unstressed."""
    built = dataclasses.replace(_drawn(), **_errors())
    home = np.asarray(mech.kinematics.as_built_home(built))
    assert np.all(np.abs(home[:3]) > 1e-4)                    # the errors move it (mm)
    np.testing.assert_allclose(np.asarray(mech.kinematics.limb_length_error(built, np.zeros(6),
                                                                           home)), 0, atol=1e-12)
    eq = mech.solve_forward(built, np.zeros(6))
    assert bool(eq.converged)
    np.testing.assert_allclose(np.asarray(eq.pose), home, rtol=0, atol=1e-11)
    assert float(np.max(eq.hinge_stress)) < 1e-6                # MPa
    assert float(mech.energy(built, eq)) < 1e-15                # N mm


def test_a_common_base_point_error_is_a_translation_of_the_whole_machine():
    """Exact identity: every base point moved by t moves the machine by t; under a dead load at
    the platform centre its inverse at a pose p is the drawing's at p - t, compliant and rigid."""
    t = np.array([0.012, -0.007, 0.004])
    built = dataclasses.replace(_drawn(), base_point_errors=np.tile(t, (6, 1)))
    shifted = POSES - np.concatenate([t, np.zeros(3)])
    np.testing.assert_allclose(np.asarray(mech.kinematics.as_built_home(built)),
                               np.concatenate([t, np.zeros(3)]), atol=1e-14)
    ours, drawn = (mech.solve_inverse(built, POSES, load=LOAD),
                   mech.solve_inverse(_drawn(), shifted, load=LOAD))
    np.testing.assert_allclose(np.asarray(ours.inputs), np.asarray(drawn.inputs), atol=1e-11)
    np.testing.assert_allclose(np.asarray(ours.corrected), np.asarray(drawn.corrected),
                               atol=1e-11)
    np.testing.assert_allclose(np.asarray(ours.hinge_stress), np.asarray(drawn.hinge_stress),
                               rtol=1e-9)


def test_a_slider_offset_shifts_the_rigid_readings_and_is_a_base_point_error_along_the_rail():
    """Exact identities: rigidly, a slider whose zero sits o_i along its rail needs the drawing's
    input minus o_i at every pose; in every model it is the base point moved by o_i a_i (the
    limbs are assembled straight at zero readings either way: compliant inputs are not simply
    shifted, as the stress-free state moves with the assembly)."""
    o = _errors()["slider_offsets"]
    built = dataclasses.replace(_drawn(), slider_offsets=o)
    np.testing.assert_allclose(np.asarray(mech.rigid_ik(built, POSES)[0]),
                               np.asarray(mech.rigid_ik(_drawn(), POSES)[0]) - o, atol=1e-12)
    along = dataclasses.replace(_drawn(), base_point_errors=o[:, None] * np.asarray(
        mech.geometry.slider_directions(_drawn())))
    ours = mech.solve_inverse(built, POSES, load=LOAD)
    np.testing.assert_allclose(np.asarray(ours.inputs),
                               np.asarray(mech.solve_inverse(along, POSES, load=LOAD).inputs),
                               atol=1e-11)
    assert np.all(np.asarray(ours.converged))


def test_a_common_platform_point_error_moves_the_platform_frame():
    """Exact identity, unloaded: platform points all moved by m (platform frame) at pose (p, R)
    are the drawing's at (p + R m, R)."""
    m = np.array([0.009, 0.004, -0.006])
    built = dataclasses.replace(_drawn(), platform_point_errors=np.tile(m, (6, 1)))
    rot = np.asarray(jax.vmap(mech.rotation.euler_to_matrix)(jnp.asarray(POSES[:, 3:])))
    moved = POSES + np.concatenate([np.einsum("nij,j->ni", rot, m), np.zeros((3, 3))], axis=1)
    ours, drawn = mech.solve_inverse(built, POSES), mech.solve_inverse(_drawn(), moved)
    np.testing.assert_allclose(np.asarray(ours.inputs), np.asarray(drawn.inputs), atol=1e-11)


def _as_built_outputs(design, poses):
    return {"inverse": mech.solve_inverse(design, poses, load=LOAD).inputs,
            "rigid_ik": mech.rigid_ik(design, poses)[0]}


@pytest.mark.heavy   # 40 s cold: the default run stays under its 10 minutes (562 s with it)
def test_derivatives_by_the_error_fields_match_finite_differences():
    """Through the compliant inverse (the as-built home and clamps, the struts' stretch, each
    hinge's radius and each strut's stiffness: the forward solve shares that mesh and the
    implicit rule) and rigid IK (which the two compliance fields do not move: exactly zero)."""
    rng = np.random.default_rng(4)
    built = dataclasses.replace(_drawn(), **_errors(),
                                hinge_radius_errors=rng.uniform(-0.005, 0.005, (6, 2)),
                                strut_stiffness_errors=rng.uniform(-0.05, 0.05, 6))
    groups = {name: idx for name, idx in gradcheck.leaf_groups(built).items()
              if name in mech.design.ERROR_FIELDS}
    assert len(groups) == 6
    report = gradcheck.check_gradients(_as_built_outputs, built, args=(POSES[1:],),
                                       groups=groups, steps=(1e-5, 1e-6))
    assert len(report) == 12
    worst = max(r.error for r in report.values())
    assert worst < 1e-6, {k: r.error for k, r in report.items()}
    compliance = ("rigid_ik:hinge_radius_errors", "rigid_ik:strut_stiffness_errors")
    assert all(abs(r.ad) > 0 for k, r in report.items() if k not in compliance)
    assert all(report[k].ad == 0 and report[k].fd == 0 for k in compliance)



def test_design_files_keep_the_error_fields(tmp_path):
    built = dataclasses.replace(_drawn(), **_errors())
    path = mech.save_design(built, tmp_path / "built.json")
    back = mech.load_design(path)
    assert back.as_built
    for name in mech.design.ERROR_FIELDS:
        np.testing.assert_array_equal(np.asarray(getattr(back, name)),
                                      np.asarray(getattr(built, name)), strict=True)
