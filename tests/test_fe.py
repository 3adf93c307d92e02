"""Our compliant model, and the Timoshenko element on its own, against independent FE codes
(OpenSees, CalculiX) on the same mesh.

Where a code is missing the tests skip with the reason; with HEXAFLEX_REQUIRE_FE=1 (set by
`.ci/run` once it has installed both) they fail instead.
"""

import dataclasses

import numpy as np
import pytest
from helpers import need_fe_code as _need, random_machine

import mechanism as mech
from mechanism import fe, frame, rotation, section
from mechanism.beams.frame_solve import FRAME_CONFIG


LOAD = mech.reference.paper_load()   # the paper's 27 N along -z (Section IV), N and N*mm
POSES = {"a": mech.pose_from_degrees([0, 2, 0, 0, 0, 1]),     # Table II poses
         "b": mech.pose_from_degrees([0, 0, 0, 3, 3, 3])}


@pytest.mark.parametrize("structure", ["a", "b"])
def test_opensees_reaches_our_inverse_pose(structure):
    # Same mesh, same element theory (Euler-Bernoulli, plain corotational strain): our inputs
    # applied in OpenSees put the platform on the target to 0.1 % (our bar; the paper's
    # ANSYS check left up to 9.49 %), and OpenSees' own inverse gives the same corrections to 1 %
    # or 2e-5 mm.
    _need(fe.opensees_available(), "openseespy (with libblas3/liblapack3)")
    design, pose = mech.paper_design(structure), POSES[structure]
    ours = mech.solve_inverse(design, pose, load=LOAD, model=mech.PLAIN_COROTATIONAL)
    achieved = fe.opensees_forward(design, np.asarray(ours.inputs), LOAD)
    assert achieved.converged and bool(ours.converged)
    assert fe.error_ratio(achieved.pose, pose, design.platform_radius) <= 1e-3
    driven = fe.fe_inverse(fe.opensees_forward, design, pose, LOAD)
    assert driven.converged and driven.residual < 1e-9
    rigid = np.asarray(mech.rigid_ik(design, pose)[0])
    fe_corrected = driven.inputs - rigid
    gap = np.abs(fe_corrected - np.asarray(ours.corrected))
    assert np.all(gap <= np.maximum(0.01 * np.abs(fe_corrected), 2e-5))


def test_opensees_home_deflection():
    _need(fe.opensees_available(), "openseespy (with libblas3/liblapack3)")
    design = mech.paper_design("a")
    achieved = fe.opensees_forward(design, np.zeros(6), LOAD)
    ours = mech.solve_forward(design, np.zeros(6), load=LOAD, model=mech.PLAIN_COROTATIONAL)
    assert float(achieved.pose[2]) == pytest.approx(float(ours.pose[2]), rel=1e-3)


# Table II's pure-z poses (mm), both structures.
PURE_Z = {f"z{z:+d}": mech.pose_from_degrees([0, 0, z, 0, 0, 0]) for z in (2, -2, 1)}
CALCULIX_CASES = [(s, "table") for s in ("a", "b")] + [(s, z) for s in ("a", "b") for z in PURE_Z]


@pytest.fixture(scope="module")
def calculix_spread():
    """The largest |CalculiX / beam theory - 1| of fe.calculix_hinge_gap, per structure."""
    spreads = {}

    def spread(structure):
        if structure not in spreads:
            gap = fe.calculix_hinge_gap(mech.paper_design(structure))
            spreads[structure] = max(abs(v - 1.0) for v in gap.values())
        return spreads[structure]

    return spread


@pytest.mark.slow
@pytest.mark.parametrize("structure, case", CALCULIX_CASES)
def test_calculix_within_its_solid_expansion_gap(structure, case, calculix_spread):
    # CalculiX expands beams into bricks: on one hinge of this mesh its stiffnesses differ from
    # beam theory by a few % (measured by fe.calculix_hinge_gap: 7.6 % at most). At Table II's
    # poses the pose error with our inputs, as a share of the rigid-IK inputs' error, stays
    # within that gap. The pure-z poses were once left out: CalculiX's lone beam ends drifted
    # sideways there (mean-rotation constraints under NLGEOM, 8.5e-4 mm, experiments/README.md).
    # Since the knot stubs of fe.calculix_deck they pass like the others (measured shares 2.6-2.9 %
    # (a), 2.4-2.9 % (b), sideways drift 2e-10 mm), so they run as ordinary cases: an
    # xfail(strict=True) would report them as unexpectedly passing. At a pure-z pose under a
    # z load the structures' three-fold symmetry about z (a law, not a fit) forbids any sideways
    # translation or tilt of the platform: CalculiX must show none (the old drift: 8.5e-4 mm).
    _need(fe.calculix_available(), "CalculiX (ccx)")
    design = mech.paper_design(structure)
    pose = POSES[structure] if case == "table" else PURE_Z[case]
    spread = calculix_spread(structure)
    assert 1e-3 < spread < 0.1
    ours = mech.solve_inverse(design, pose, load=LOAD)
    achieved = fe.calculix_forward(design, np.asarray(ours.inputs), LOAD)
    rigid = fe.calculix_forward(design, np.asarray(mech.rigid_ik(design, pose)[0]), LOAD)
    assert achieved.converged and rigid.converged
    ours_ratio = fe.error_ratio(achieved.pose, pose, design.platform_radius)
    rigid_ratio = fe.error_ratio(rigid.pose, pose, design.platform_radius)
    assert ours_ratio < spread * rigid_ratio
    if case != "table":
        for sol in (achieved, rigid):
            assert np.all(np.abs(sol.pose[[0, 1]]) < 1e-6), sol.pose       # mm
            assert np.all(np.abs(sol.pose[[3, 4]]) < 1e-8), sol.pose       # rad


def test_opensees_script_runs_by_hand(tmp_path):
    # The exported script is the same model: run as a separate Python process it prints the
    # centre node where opensees_forward finds it.
    _need(fe.opensees_available(), "openseespy (with libblas3/liblapack3)")
    import ast
    import subprocess
    import sys
    design = mech.paper_design("a")
    inputs = np.asarray(mech.rigid_ik(design, POSES["a"])[0])
    script = tmp_path / "model.py"
    script.write_text(fe.opensees_script(design, inputs, LOAD))
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         check=True).stdout.splitlines()
    assert out[0] == "converged True"
    centre = np.array(ast.literal_eval(out[1].split(" ", 1)[1]))   # "1 [x, y, z]"
    direct = fe.opensees_forward(design, inputs, LOAD)
    z0 = float(mech.geometry.home_height(design))
    np.testing.assert_allclose(centre - [0, 0, z0], direct.pose[:3], atol=1e-9)


def test_calculix_deck_is_plain_text_with_the_model():
    # The deck a user runs by hand: every limb node, circular sections by diameter, NLGEOM.
    design = mech.paper_design("b")
    deck = fe.calculix_deck(design, np.zeros(6), LOAD)
    n_e = 2 * design.elements_per_hinge + design.elements_per_strut
    assert "*STEP, NLGEOM" in deck and deck.count("SECTION=CIRC") == 24
    assert f"1, 3, {-27.0:.12g}" in deck
    assert f"{2 * float(design.hinge_radius):.12g}, {2 * float(design.hinge_radius):.12g}" in deck
    node_lines = deck.split("*NODE, NSET=NALL\n")[1].split("*")[0].strip().splitlines()
    # centre, limbs (B32R: 2 n_e + 1 nodes), spoke midpoints, knot stubs (2 nodes each)
    assert len(node_lines) == 1 + 6 * (2 * n_e + 1) + 6 + 12


def test_calculix_strut_extensions_as_thermal_expansion():
    # The PZT extensions, imposed in CalculiX as thermal strains of the struts (an independent
    # implementation: solid-expanded B32R beams), move the loaded platform as in our model. The
    # reference is the rigid 6-SPS micro motion (limb lengths L + e, no hinge stiffness), 18 %
    # away from ours: the hinges' bending takes part of each extension. CalculiX stays within its
    # hinge stiffness gap (fe.calculix_hinge_gap: a few %) of that share.
    _need(fe.calculix_available(), "CalculiX (ccx)")
    import jax
    import jax.numpy as jnp

    from mechanism.kinematics import limb_length_error
    design, pose = mech.paper_design("b"), POSES["a"]
    inputs = np.asarray(mech.rigid_ik(design, pose)[0])
    ext = np.array([10.0, -5.0, 3.0, 0.0, 7.0, -8.0]) * 1e-3
    fe_motion = (fe.calculix_forward(design, inputs, LOAD, extensions=ext).pose
                 - fe.calculix_forward(design, inputs, LOAD).pose)
    ours = [mech.solve_forward(design, inputs, load=LOAD, extensions=e).pose
            for e in (np.zeros(6), ext)]
    our_motion = np.asarray(ours[1] - ours[0])
    jac = jax.jacfwd(lambda p: limb_length_error(design, jnp.asarray(inputs), p))(ours[0])
    rigid_motion = np.linalg.solve(np.asarray(jac), ext)
    spread = max(abs(v - 1.0) for v in fe.calculix_hinge_gap(design).values())
    scale = np.max(np.abs(our_motion))
    assert np.max(np.abs(rigid_motion - our_motion)) > 0.1 * scale      # the hinges matter
    assert np.max(np.abs(fe_motion - our_motion)) < spread * np.max(
        np.abs(rigid_motion - our_motion))


# One element theory against OpenSees', on a large deflection: a short, shear-flexible cantilever
# (5 mm long, 1 mm radius: Phi = 0.35 over the whole length, so shear adds Phi / 4 = 8.8 % to the
# linear tip deflection) under a fixed tip force P = 3 EI / L^2 (the tip turns by 55 degrees).
TIMO_E, TIMO_NU, TIMO_L, TIMO_N = 130_000.0, 0.3, 5.0, 4
TIMO_G = TIMO_E / (2 * (1 + TIMO_NU))
TIMO_SEC = section.circular(1.0, TIMO_NU)


def _opensees_tip(element, load, shear_modulus=TIMO_G, transf="Corotational", steps=10):
    """Tip (ux, uy, rz) of the OpenSees cantilever (TIMO_N elements along x, clamped at x = 0)
    under a tip force `load` along y, N, in `steps` load steps."""
    import openseespy.opensees as ops
    a, i, j = (float(v) for v in (TIMO_SEC.area, TIMO_SEC.inertia_z, TIMO_SEC.torsion))
    kappa, n = float(TIMO_SEC.shear_factor_y), TIMO_N
    ops.wipe()
    ops.model("basic", "-ndm", 3, "-ndf", 6)
    for k in range(n + 1):
        ops.node(k + 1, TIMO_L * k / n, 0.0, 0.0)
    ops.fix(1, 1, 1, 1, 1, 1, 1)
    ops.geomTransf(transf, 1, 0.0, 0.0, 1.0)
    if element == "force":
        # Force-based, elastic section with shear areas kappa A: exact Timoshenko flexibility
        # (3 Lobatto points integrate the linear moment's M^2 and the constant shear exactly).
        ops.section("Elastic", 1, TIMO_E, a, i, i, shear_modulus, j, kappa, kappa)
        ops.beamIntegration("Lobatto", 1, 1, 3)
    for k in range(n):
        if element == "force":
            ops.element("forceBeamColumn", k + 1, k + 1, k + 2, 1, 1)
        elif element == "timoshenko":
            ops.element("ElasticTimoshenkoBeam", k + 1, k + 1, k + 2, TIMO_E, shear_modulus, a,
                        j, i, i, kappa * a, kappa * a, 1)
        else:
            ops.element("elasticBeamColumn", k + 1, k + 1, k + 2, a, TIMO_E, shear_modulus, j,
                        i, i, 1)
    ops.timeSeries("Linear", 1)
    ops.pattern("Plain", 1, 1)
    ops.load(n + 1, 0.0, float(load), 0.0, 0.0, 0.0, 0.0)
    for name, args in (("constraints", ("Plain",)), ("numberer", ("RCM",)),
                       ("system", ("BandGen",)), ("test", ("NormDispIncr", 1e-12, 50)),
                       ("algorithm", ("Newton",)), ("integrator", ("LoadControl", 1.0 / steps)),
                       ("analysis", ("Static",))):
        getattr(ops, name)(*args)
    assert ops.analyze(steps) == 0
    return np.array(ops.nodeDisp(n + 1))[[0, 1, 5]]


def _our_tip(load, shear_modulus=TIMO_G, model=mech.BeamModel(shear=True, bowing=False)):
    """Tip (ux, uy, rz) of the same cantilever in solve_frame (numerics as test_frame's
    Mattiasson cantilever: the same compiled program)."""
    n = TIMO_N
    nodes = np.stack([np.linspace(0, TIMO_L, n + 1), np.zeros(n + 1), np.zeros(n + 1)], 1)
    fr = frame.make_frame(nodes, np.stack([np.arange(n), np.arange(1, n + 1)], 1), TIMO_SEC,
                          TIMO_E, shear_modulus, model)
    fixed = np.zeros((n + 1, 6), bool)
    fixed[0] = True
    forces = np.zeros((n + 1, 3))
    forces[-1, 1] = load
    sol = mech.solve_frame(fr, fixed, forces, np.zeros((n + 1, 3)),
                           dataclasses.replace(FRAME_CONFIG, load_steps=10, tol=1e-9))
    assert bool(sol.converged)
    tip = np.asarray(sol.state.positions[-1]) - nodes[-1]
    return np.array([tip[0], tip[1], float(rotation.log_so3(sol.state.rotations[-1])[2])])


def test_timoshenko_corotational_against_opensees():
    # Reference: OpenSees' corotational Timoshenko beam (geomTransf Corotational; the force-based
    # element with an elastic shear section), the same mesh and load; ours with
    # BeamModel(shear=True, bowing=False) (OpenSees has no bowing term: its local axial strain is
    # the chord's, as PLAIN_COROTATIONAL's).
    # OpenSees' ElasticTimoshenkoBeam is the same element in the linear range (checked below
    # against F L^3/(3EI) + F L/(kappa G A)), but under geomTransf Corotational OpenSees 3.7
    # runs it with the PDelta transformation (ElasticTimoshenkoBeam3d.cpp: "Unsupported
    # Corotational transformation assigned. Using PDelta transformation instead."): its tip
    # stays on the linear solution at any load, asserted below, so it is no large-deflection
    # reference. Should a later OpenSees support it, that assertion fails and says so.
    # Expected agreement: not round-off. OpenSees' corotated frame (CorotCrdTransf3d, Crisfield's
    # mid-point rule e2 = r2 - (e1 + r1)(r2 . e1)/2, not re-orthonormalised) and its local
    # rotations (asin of the skew part of e^T R) equal ours (exact frame, log map) but for terms
    # of higher order in the angle between the chord and the mean nodal triad. In a shear-rigid
    # element that angle is O(h^2) (the Euler-Bernoulli pair agrees to 1e-4, 2e-6, 4e-8 of the
    # tip motion at 2, 4, 8 elements, measured); in a Timoshenko element it is the shear angle
    # V / (kappa G A) (0.088 rad here), which no mesh removes: measured 8.2e-4 mm of uy = 3.29 mm
    # at 4 elements (5.9e-4 at 8), 0.45 % of the shear effect, and 22 times smaller with G four
    # times larger (the shear effect: 4 times smaller). So: within 1 % of the shear effect, and
    # falling faster than it as G grows (a wrong shear stiffness would fall with it).
    _need(fe.opensees_available(), "openseespy (with libblas3/liblapack3)")
    ei = TIMO_E * float(TIMO_SEC.inertia_z)
    small = 1e-3
    linear = small * (TIMO_L**3 / (3 * ei) + TIMO_L / (float(TIMO_SEC.shear_factor_y) * TIMO_G *
                                                      float(TIMO_SEC.area)))
    for element in ("force", "timoshenko"):
        assert _opensees_tip(element, small, transf="Linear", steps=1)[1] == pytest.approx(
            linear, rel=1e-9)
    load = 3 * ei / TIMO_L**2
    assert _opensees_tip("timoshenko", load)[1] == pytest.approx(linear * load / small, rel=1e-9)
    gaps, effects = [], []
    for g in (TIMO_G, 4 * TIMO_G):
        theirs = _opensees_tip("force", load, g)
        effect = theirs - _opensees_tip("euler", load, g)       # OpenSees' own shear effect
        ours = _our_tip(load, g)
        assert theirs[2] > 0.8                                  # a large rotation, rad
        gaps.append(np.abs(ours - theirs).max())
        effects.append(np.abs(effect).max())
        assert gaps[-1] < 0.01 * effects[-1], (g, ours, theirs, effect)
    assert effects[0] > 0.04 * 3.0                              # 5 % of uy = 3.29 mm
    assert gaps[1] < gaps[0] / 8 and effects[1] > effects[0] / 6, (gaps, effects)


def test_opensees_reaches_our_inverse_pose_on_an_as_built_machine():
    """Every as-built error field in the FE model too: a machine built to the tolerance table
    (`helpers.random_machine`: points, lengths, slider directions, moduli, each hinge's radius,
    +-0.01 mm offsets; OpenSees draws each strut at its built length, we impose its error as a
    stretch) reaches the target in OpenSees with our as-built inputs to 0.1 %, while the
    drawing's inputs miss it by far more than that."""
    _need(fe.opensees_available(), "openseespy (with libblas3/liblapack3)")
    design = random_machine(mech.paper_design("a"), 7, slider_offset=0.01)
    pose = POSES["a"]
    ours = mech.solve_inverse(design, pose, load=LOAD, model=mech.PLAIN_COROTATIONAL)
    drawn = mech.solve_inverse(mech.paper_design("a"), pose, load=LOAD,
                               model=mech.PLAIN_COROTATIONAL)
    achieved = fe.opensees_forward(design, np.asarray(ours.inputs), LOAD)
    missed = fe.opensees_forward(design, np.asarray(drawn.inputs), LOAD)
    assert achieved.converged and missed.converged and bool(ours.converged)
    reached = fe.error_ratio(achieved.pose, pose, design.platform_radius)
    assert reached <= 1e-3
    assert fe.error_ratio(missed.pose, pose, design.platform_radius) > 30 * reached
