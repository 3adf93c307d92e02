"""The limb as a solid (`mechanism.verify.solid`): the C3D10 pipeline (gmsh mesh, CalculiX deck, the
reactions read back) against closed-form beam theory on a plain cylinder, the invalid requests,
a failed run flagged, and (slow) design (a)'s limb against the beam model and its compensated
drawing."""

import dataclasses

import numpy as np
import pytest
from helpers import need_fe_code, need_package

import mechanism as mech
from mechanism import fe, solid, solid_mesh


def _need_tools():
    need_package("gmsh")
    need_fe_code(fe.calculix_available(), "CalculiX ccx")


def _design():
    return mech.paper_design("a")


def test_invalid_fillets_and_sizes_raise_naming_the_quantity():
    d = _design()
    step = float(d.strut_radius - d.hinge_radius)
    for rho, what in ((-0.1, "fillet_radius must be >= 0"), (step, "step from hinge to strut"),
                      (step + 1.0, "step from hinge to strut"), (float("nan"), "fillet_radius")):
        with pytest.raises(ValueError, match=what):
            solid_mesh.limb_solid_mesh(d, rho, 0.4, 2.0)
    with pytest.raises(ValueError, match="size_hinge"):
        solid_mesh.limb_solid_mesh(d, 0.5, 0.0, 2.0)
    with pytest.raises(ValueError, match="size_strut"):
        solid_mesh.limb_solid_mesh(d, 0.5, 0.4, -1.0)
    with pytest.raises(ValueError, match="size_fillet"):
        solid_mesh.limb_solid_mesh(d, 0.5, 0.4, 2.0, size_fillet=0.0)
    short = dataclasses.replace(d, hinge_length=3.0, strut_length=float(d.limb_length) - 6.0)
    with pytest.raises(ValueError, match="fillets overlap"):
        solid_mesh.check_fillet(short, 1.5)


def test_cylinder_end_stiffness_matches_closed_form_beam_theory():
    """A cylinder of the paper's hinge radius, L / d = 10, clamped at both end faces (rigid
    bodies), second-order tetrahedra of 0.35 mm (about 4 across): its linear end stiffness
    against Timoshenko's clamped beam (Przemieniecki, "Theory of Matrix Structural Analysis",
    1968, sec. 5.6; `beam.linear_stiffness`): EA / L, 12 EI / (L^3 (1 + Phi)),
    6 EI / (L^2 (1 + Phi)), (4 + Phi) EI / (L (1 + Phi)), GJ / L, with Cowper's shear factor.

    The rigid end faces also hold the end sections' Poisson contraction and shear warping, which
    stiffens a cylinder by O(d / L): measured +0.54 % axially and +1.1 to +1.3 % in bending at
    L / d = 10 (+1.1 % and +1.9 to +2.4 % at L / d = 5; 0.35 and 0.25 mm elements agree to
    0.1 %), none in torsion (1e-5): the tolerances below are those with a margin."""
    _need_tools()
    d = _design()
    r = float(d.hinge_radius)
    length = 20.0 * r
    mesh = solid_mesh.cylinder_solid_mesh(r, length, 0.5 * r)
    k = solid.solid_stiffness(d, mesh)
    assert k.converged, k.result
    e, nu = float(d.hinge_material.youngs_modulus), float(d.hinge_material.poisson_ratio)
    g = e / (2 * (1 + nu))
    area, inertia = np.pi * r**2, np.pi * r**4 / 4
    kappa = 6 * (1 + nu) / (7 + 6 * nu)
    phi = 12 * e * inertia / (kappa * g * area * length**2)
    closed = np.array([e * area / length, 12 * e * inertia / (length**3 * (1 + phi)),
                       -6 * e * inertia / (length**2 * (1 + phi)),
                       (4 + phi) * e * inertia / (length * (1 + phi)), g * 2 * inertia / length])
    ratio = k.terms / closed - 1
    assert abs(ratio[4]) < 1e-3, ratio              # torsion
    assert 0 < ratio[0] < 0.01, ratio               # axial
    assert np.all((ratio[1:4] > 0) & (ratio[1:4] < 0.02)), ratio   # shear, coupling, bending


def test_a_failed_calculix_run_is_flagged_not_silent():
    """Tetrahedra turned inside out (two corners swapped): ccx stops on their negative
    Jacobians; the result says so, with NaN reactions and stresses, converged False."""
    _need_tools()
    d = _design()
    r = float(d.hinge_radius)
    mesh = solid_mesh.cylinder_solid_mesh(r, 10 * r, r)
    inverted = mesh.elements.copy()
    inverted[:, [1, 2]] = inverted[:, [2, 1]]
    bad = mesh._replace(elements=inverted)
    motion = solid.LimbMotion(np.zeros((2, 3)), np.array([[0.0] * 3, [0.0, 0.0, 1e-3]]),
                              np.eye(3), 0)
    out = solid.solve_solid_limb(d, bad, motion)
    assert not out.converged
    assert "ccx" in out.result
    assert np.all(np.isnan(out.reactions)) and np.isnan(out.peak_stress)


def test_the_beam_limb_reproduces_the_mechanism_solve():
    """`beam_limb` (the limb as a frame, both ends held at its end motions) gives the limb end
    forces of the mechanism's own inverse solve at a loaded pose (the same elements), and
    `limb_motion` the limb's straight, stress-free home as zero motion."""
    d = _design()
    load = np.asarray(mech.reference.paper_load())
    worst = solid.worst_pose(d, np.array([[2.0, -1.0, 1.0, 0.0, 0.0, 0.0]]), load)
    beam = solid.beam_limb(d, worst.motion)
    assert beam.converged
    scale = np.max(np.abs(worst.reactions))
    np.testing.assert_allclose(beam.reactions, worst.reactions, atol=1e-6 * scale)
    home = mech.rigid_ik(d, np.zeros(6))[0]
    rest = solid.limb_motion(d, home, np.array([0.0, 0.0, float(mech.geometry.home_height(d))]),
                             np.eye(3), 2)
    np.testing.assert_allclose(rest.translations, 0.0, atol=1e-12)
    np.testing.assert_allclose(rest.rotations, 0.0, atol=1e-12)
    # the shoulders' nominal stresses bound the hinge's sampled ones, which hold them
    assert np.isclose(beam.nominal_stress(0.0, 0), beam.junction_stress[0])
    assert np.isclose(beam.nominal_stress(float(d.limb_length), 3), beam.junction_stress[3])


@pytest.mark.slow
def test_the_limb_solid_against_the_beam_model_coarse():
    """The paper's design (a) limb at a loaded pose, a coarse mesh with 0.5 mm fillets: the
    solid's end moments within 3 % of the beam model's (measured 2.4 % lower: the strut and the
    bosses yield at the shoulders where the beam's hinges are clamped, more than the fillets
    stiffen them; `experiments.solid_hinge`: +5 % at 1 mm fillets on the committed design), and
    a drawing with hinges `lengthened` by `compensating_lengthening` (here -0.34 mm) closer, within
    1 % (measured 0.49 %); the two clamp-side shoulders (the same section forces) with like peaks,
    stress concentration factors between 1 and 1.5 at every shoulder."""
    _need_tools()
    d = _design()
    load = np.asarray(mech.reference.paper_load())
    worst = solid.worst_pose(d, np.array([[3.0, -1.0, -1.0, 0.0, 0.0, 0.0]]), load)
    beam = solid.beam_limb(d, worst.motion)
    r = solid.compare_limb(d, worst.motion, 0.5, 0.5, 3.0, 0.125, beam)
    assert r.converged, r.result
    assert np.all(np.abs(r.moment_ratio) < 0.03), r.moment_ratio
    assert np.all(r.kt > 1.0) and np.all(r.kt < 1.5), r.kt
    assert abs(r.solid_stress[0] / r.solid_stress[3] - 1) < 0.05, r.solid_stress
    assert r.limb_kt >= np.max(r.solid_stress) / r.beam_hinge_stress - 1e-12
    delta = solid.compensating_lengthening(d, np.mean(r.moment_ratio))
    drawn = solid.compare_limb(d, worst.motion, 0.5, 0.5, 3.0, 0.125, beam,
                               solid_design=solid.lengthened(d, delta))
    assert drawn.converged, drawn.result
    assert np.isclose(drawn.hinge_length, float(d.hinge_length) + delta)
    assert np.all(np.abs(drawn.moment_ratio) < 0.01), drawn.moment_ratio
    assert np.all(np.abs(drawn.moment_ratio) < np.abs(r.moment_ratio))
