"""The micro stage: strut PZT extensions in the beam model, the PRBM, macro-micro positioning.

References: the round trips between independently converged solves (forward, inverse, micro);
second-order convergence of the linearisation; the PRBM as a model built on other assumptions
(rigid links, spring joints), within the library's stated criterion `prbm.GOOD_ENOUGH`; the
macro-micro targets (1e-6 mm, 1e-6 rad); central differences for the gradients.
The check against CalculiX (thermal expansion of the struts) is in test_fe.py.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import prbm
from optimize import objectives


LOAD = mech.reference.paper_load()   # the paper's 27 N along -z (Section IV), N and N*mm
EXT = np.array([10.0, -5.0, 3.0, 0.0, 7.0, -8.0]) * 1e-3      # mm, inside +-16 um
MACRO_POSE = mech.pose_from_degrees([0, 2, 0, 0, 0, 1])          # the paper's fourth pose
PAPER_POSES = mech.pose_from_degrees(
    [row["pose"] for row in mech.reference.paper_tables()["table2"]])


@functools.cache
def _macro_inputs(structure):
    return np.asarray(mech.rigid_ik(mech.paper_design(structure), MACRO_POSE)[0])


def test_zero_extensions_are_the_macro_model():
    d = mech.paper_design("b")
    inputs = _macro_inputs("b")
    plain = mech.solve_forward(d, inputs, load=LOAD)
    zero = mech.solve_forward(d, inputs, load=LOAD, extensions=np.zeros(6))
    np.testing.assert_array_equal(np.asarray(zero.pose), np.asarray(plain.pose))
    np.testing.assert_array_equal(np.asarray(plain.extensions), np.zeros(6))
    # The micro solve (unknown extensions, platform held) at the pose the macro model reached
    # finds zero extensions: a different Newton on different unknowns, to 1e-12 mm.
    micro = mech.solve_micro(d, plain.pose, inputs, load=LOAD)
    assert bool(micro.converged) and int(micro.result) == 0
    assert np.max(np.abs(np.asarray(micro.extensions))) < 1e-12
    # With extensions, forward, inverse (sliders) and micro (extensions) close on each other.
    moved = mech.solve_forward(d, inputs, load=LOAD, extensions=EXT)
    back = mech.solve_inverse(d, moved.pose, load=LOAD, extensions=EXT)
    np.testing.assert_allclose(np.asarray(back.inputs), inputs, rtol=0, atol=1e-10)
    again = mech.solve_micro(d, moved.pose, inputs, load=LOAD)
    np.testing.assert_allclose(np.asarray(again.extensions), EXT, rtol=0, atol=1e-12)


def test_micro_motion_is_the_jacobian_times_the_extension_to_second_order():
    d = mech.paper_design("a")
    inputs = _macro_inputs("a")

    def pose(e):
        return mech.solve_forward(d, inputs, load=LOAD, extensions=e).pose

    base, slope = jax.jvp(pose, (jnp.zeros(6),), (jnp.asarray(EXT),))   # J e, implicitly
    base, slope = np.asarray(base), np.asarray(slope)
    remainders = []
    for h in (1.0, 0.5, 0.25):
        moved = np.asarray(mech.solve_forward(d, inputs, load=LOAD, extensions=h * EXT).pose)
        remainders.append(np.max(np.abs(moved - base - h * slope)))
    motion = np.max(np.abs(slope))
    assert remainders[0] < 1e-2 * motion                 # nearly linear over +-10 um
    for big, small in zip(remainders, remainders[1:], strict=False):
        assert 3.5 < big / small < 4.5                   # the remainder is second order


ROTATED_POSE = mech.pose_from_degrees([0, 0, 0, 3, 3, 3])       # the paper's rotated pose


@pytest.mark.heavy
def test_prbm_is_good_enough_at_the_worst_paper_pose():
    # The library's stated criterion (`prbm.GOOD_ENOUGH`, 1 %: the PRBM's extensions for a
    # micro motion within 1 % of the beam model's, 0.16 um of the +-16 um stacks), by the
    # experiment's measure (`prbm.compare_with_beam`: the largest error over its sample of micro
    # motions within +-20 um, +-1 mrad, as a share of the largest beam extension; the sample of
    # `experiments.micro_stage`, 32 motions, seed 0), at the paper's pose where the PRBM is
    # furthest from the beam model (the rotated one, [0, 0, 0, 3, 3, 3] deg,
    # experiments/README.md) and at home, for both structures. Its stiffness meets the same 1 %
    # only near home (experiments/README.md): checked at home. (The measure depends on the
    # sample: on the first 8 motions the rotated pose gives 1.05 % (a) and 1.03 % (b).)
    offsets = prbm.micro_motions(32)
    for structure in "ab":
        d = mech.paper_design(structure)
        worst = prbm.compare_with_beam(d, ROTATED_POSE, offsets, LOAD)
        assert worst["converged"]
        assert worst["extension_error"] < prbm.GOOD_ENOUGH, (structure, worst)
        home = prbm.compare_with_beam(d, np.zeros(6), offsets, LOAD)
        assert home["converged"]
        assert home["extension_error"] < prbm.GOOD_ENOUGH, (structure, home)
        assert home["stiffness_error"] < prbm.GOOD_ENOUGH, (structure, home)
        # the PRBM's inverse returns the extensions its forward solve was given
        inputs = _macro_inputs(structure)
        moved = prbm.prbm_forward(d, inputs, EXT, load=LOAD)
        assert bool(moved.converged) and int(moved.result) == 0
        inv = prbm.prbm_inverse(d, np.repeat(np.asarray(moved.pose)[None], 8, axis=0), inputs,
                                load=LOAD)                # the batch size of prbm_error's
        np.testing.assert_allclose(np.asarray(inv.extensions), np.tile(EXT, (8, 1)), rtol=0,
                                   atol=1e-12)


def test_prbm_springs_are_the_stated_formulas():
    # K_b = E I / l_f, K_t = G J / l_f (Howell's small-length flexural pivot), the link's axial
    # spring both hinges and the strut in series: by hand for Table I (r_f 0.9 mm, l_f 12 mm,
    # E_h 130 GPa, nu 0.3; r_s 4 mm, l_s 76 mm, E_s 70 GPa).
    k = prbm.springs(mech.paper_design("a"))
    inertia = np.pi * 0.9**4 / 4
    assert float(k.bending) == pytest.approx(130000.0 * inertia / 12.0, rel=1e-12)
    assert float(k.torsion) == pytest.approx(130000.0 / 2.6 * 2 * inertia / 12.0, rel=1e-12)
    axial = 1 / (24.0 / (130000.0 * np.pi * 0.81) + 76.0 / (70000.0 * np.pi * 16.0))
    assert float(k.axial) == pytest.approx(axial, rel=1e-12)


@pytest.mark.slow
def test_macro_micro_reaches_the_paper_poses():
    # The target: 1e-6 mm and 1e-6 rad in the model, or the stroke not enough, named.
    short = {}
    for structure in "ab":
        d = mech.paper_design(structure)
        r = mech.solve_macro_micro(d, PAPER_POSES, LOAD, macro="rigid")
        assert np.all(np.asarray(r.converged))
        assert np.max(np.asarray(r.translation_error)) < 1e-6
        assert np.max(np.asarray(r.rotation_error)) < 1e-6
        ext = np.asarray(r.extensions)
        beyond = np.any((ext < float(d.extension_min)) | (ext > float(d.extension_max)), axis=1)
        flagged = (np.asarray(r.result) & mech.Result.OUTSIDE_EXTENSION) != 0
        np.testing.assert_array_equal(flagged, beyond)
        short[structure] = [tuple(row["pose"]) for row, b in zip(
            mech.reference.paper_tables()["table2"], beyond, strict=True) if b]
        # the compliant macro law leaves nothing for the PZTs in the model
        c = mech.solve_macro_micro(d, PAPER_POSES, LOAD, macro="compliant")
        assert np.max(np.abs(np.asarray(c.extensions))) < 1e-9
        assert np.max(np.asarray(c.translation_error)) < 1e-6
    # Named (experiments/README.md): only the rotated pose needs more than the +-16 um stack
    # (62 um on both structures); the other five need at most 12.9 um (a) and 12.0 um (b).
    assert short == {"a": [(0, 0, 0, 3, 3, 3)], "b": [(0, 0, 0, 3, 3, 3)]}


def test_micro_stroke_measure_bounds_the_share_of_the_stroke():
    # The optimisation's measure: a smooth maximum at or above the largest share of the stroke,
    # by at most temperature * ln(count) / half stroke; over 1 where a strut runs out of stroke.
    d = mech.paper_design("b")
    poses = PAPER_POSES[[3, 4]]                        # within the stroke, and beyond it
    value, ok = objectives.micro_stroke_at(d, poses, LOAD)
    ext, _ = objectives.micro_extensions(d, poses, LOAD)
    share = np.asarray(objectives.stroke_share(d, ext))
    bias = objectives.LOOP.temperature * np.log(share.size) / (0.5 * mech.design.PZT_STROKE)
    assert bool(ok) and share.max() <= float(value) <= share.max() + bias
    assert share[0].max() < 1.0 < share[1].max()


def test_bad_micro_input_gets_a_code_or_an_error():
    d = mech.paper_design("b")
    inputs = _macro_inputs("b")
    beyond = mech.solve_forward(d, inputs, load=LOAD, extensions=np.full(6, 0.02))
    assert bool(beyond.converged)
    assert int(beyond.result) & mech.Result.OUTSIDE_EXTENSION
    assert "PZT" in mech.describe(beyond.result)
    with pytest.raises(ValueError, match="extensions contains non-finite"):
        mech.solve_forward(d, inputs, load=LOAD, extensions=[0, 0, np.nan, 0, 0, 0])
    traced = jax.jit(lambda e: mech.solve_forward(d, inputs, load=LOAD, extensions=e).result)
    assert int(traced(jnp.array([0, 0, jnp.inf, 0, 0, 0.0]))) & mech.Result.NONFINITE
    far = mech.solve_macro_micro(d, [0.0, 0.0, 40.0, 0.0, 0.0, 0.0], LOAD)  # above every limb
    assert int(far.result) & mech.Result.UNREACHABLE
    with pytest.raises(ValueError, match="macro must be one of"):
        mech.solve_macro_micro(d, MACRO_POSE, LOAD, macro="pid")
    with pytest.raises(ValueError, match="extension_min"):
        dataclasses.replace(d, extension_min=0.02)


def _fd4(fn, h):
    return (8 * (fn(h) - fn(-h)) - (fn(2 * h) - fn(-2 * h))) / (12 * h)


@pytest.mark.slow
@pytest.mark.heavy
def test_micro_stage_gradients_match_finite_differences():
    # Reverse mode through the macro-micro extensions (rigid law: solve_micro at rigid IK) and
    # the optimisation's micro-stroke measure, in the design and the pose, against fourth-order
    # central differences.
    d = mech.paper_design("b")
    rng = np.random.default_rng(3)
    c = rng.normal(size=6)
    pose_dir = np.concatenate([rng.normal(size=3), 0.01 * rng.normal(size=3)])
    design_dir = np.array([0.01, 1.0])                   # hinge radius, platform radius (mm)

    def shifted(h):
        return dataclasses.replace(d, hinge_radius=float(d.hinge_radius) + h * design_dir[0],
                                   platform_radius=float(d.platform_radius) + h * design_dir[1])

    def scalar(design, pose):
        inputs = mech.rigid_ik(design, pose)[0]
        extensions = mech.solve_micro(design, pose, inputs, LOAD).extensions
        share = objectives.micro_stroke_at(design, pose[None], LOAD)[0]
        return extensions @ c + 0.01 * share

    pose = jnp.asarray(MACRO_POSE)
    np.testing.assert_array_equal(   # what solve_macro_micro returns under the rigid law
        np.asarray(mech.solve_macro_micro(d, MACRO_POSE, LOAD).extensions),
        np.asarray(mech.solve_micro(d, MACRO_POSE, mech.rigid_ik(d, MACRO_POSE)[0],
                                    LOAD).extensions))
    g_design, g_pose = jax.grad(scalar, argnums=(0, 1))(d, pose)
    ad_design = float(g_design.hinge_radius) * design_dir[0] \
        + float(g_design.platform_radius) * design_dir[1]
    # steps where the fourth-order truncation (h^4) and the solves' noise (1e-11 mm / h) are
    # both below 1e-6 of the derivative (measured over h = 1e-1 .. 1e-4)
    fd_design = _fd4(lambda h: float(scalar(shifted(h), pose)), 3e-2)
    assert ad_design == pytest.approx(fd_design, rel=1e-5)
    ad_pose = float(np.asarray(g_pose) @ pose_dir)
    fd_pose = _fd4(lambda h: float(scalar(d, pose + h * pose_dir)), 1e-2)
    assert ad_pose == pytest.approx(fd_pose, rel=1e-5)

    # the PRBM's pose in the extensions and the hinge radius, forward mode
    inputs = _macro_inputs("b")
    w = rng.normal(size=6)

    def prbm_pose(design, e):
        return prbm.prbm_forward(design, inputs, e, LOAD).pose @ w

    paths, tree = jax.tree_util.tree_flatten_with_path(d)
    unit = jax.tree_util.tree_unflatten(tree, [   # unflattening does not validate (zero sizes)
        jnp.full_like(leaf, 1.0 if path[0].name == "hinge_radius" else 0.0)
        for path, leaf in paths])
    tangent = (unit, jnp.asarray(EXT))
    _, ad = jax.jvp(prbm_pose, (d, jnp.zeros(6)), tangent)
    fd = _fd4(lambda h: float(prbm_pose(dataclasses.replace(
        d, hinge_radius=float(d.hinge_radius) + h), h * EXT)), 1e-4)
    assert float(ad) == pytest.approx(fd, rel=1e-5)
