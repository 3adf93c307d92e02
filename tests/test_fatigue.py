"""Fatigue (`mechanism.analysis.fatigue`): hand-worked cycles of a round section, the S-N
curves at their sources' own points, the stage's cycles against the solver's peak stresses, and
the fatigue-limited workspace of (b) at 1e9 cycles beside its stress-limited one."""

import dataclasses

import numpy as np
import pytest

import mechanism as mech
from mechanism.analysis import fatigue
from mechanism.analysis.workspace import sphere_quadrature


R = 0.5                                   # mm: a hinge-sized round section
AREA, INERTIA = np.pi * R**2, np.pi * R**4 / 4
PROPS = (R, AREA, INERTIA, 2 * INERTIA)   # c, A, I, J (solid circle: J = 2 I)


def cycle(states, ultimate=fatigue.C17200_TF00.ultimate):
    """One element's cycle through `states` [(N, M_y, M_z, T)] (N, N*mm), both ends alike."""
    s = np.asarray(states, np.float64)
    moments = np.repeat(s[:, None, 1:3], 2, axis=1)          # (m, 2 ends, 2)
    return float(fatigue.cycle_amplitudes(s[:, 0], moments, s[:, 3], PROPS, ultimate))


def test_a_hand_worked_bending_cycle():
    """0 -> (N = 20 N, M = 10 N*mm, T = 5 N*mm) -> 0 on a 0.5 mm radius, by hand:
    sigma = N / A + M c / I = 25.465 + 101.859 = 127.324 MPa, tau = T c / J = 25.465 MPa;
    sigma_a = sigma_m = 63.662, tau_a = tau_m = 12.732; von Mises of each
    sqrt(63.662^2 + 3 * 12.732^2) = 67.373 MPa; Goodman with S_u = 1034 MPa:
    67.373 / (1 - 67.373 / 1034) = 72.069 MPa. Turning the moment's plane changes nothing; a
    fully reversed moment of the same size, 101.859 MPa amplitude about a zero mean (the axial
    force and torque held) gives sqrt(101.859^2 + 0) over (1 - sqrt(25.465^2 + 3 * 25.465^2)
    / 1034) = 101.859 / 0.95074 = 107.136 MPa."""
    assert cycle([(0, 0, 0, 0), (20, 10, 0, 5)]) == pytest.approx(72.069, rel=1e-4)
    c, s = np.cos(0.7), np.sin(0.7)
    assert cycle([(0, 0, 0, 0), (20, 10 * c, 10 * s, 5)]) == pytest.approx(72.069, rel=1e-4)
    assert cycle([(20, 10, 0, 5), (20, -10, 0, 5)]) == pytest.approx(107.136, rel=1e-4)
    # a compressive mean earns no credit: the same amplitude as the tensile one
    assert cycle([(0, 0, 0, 0), (-20, 10, 0, 5)]) == pytest.approx(72.069, rel=1e-4)


@pytest.mark.parametrize("curve, s_ref, n_ref", [(fatigue.C17200_TF00, 240.0, 1e8),
                                                 (fatigue.AL2024_T4, 138.0, 5e8)])
def test_constant_amplitude_lives_at_the_curves_own_points(curve, s_ref, n_ref):
    """A fully reversed bending cycle of the published fatigue strength (C17200 TF00 rod: 35 ksi
    at 1e8 cycles, Brush Wellman's guide; 2024-T4: 20 ksi at 5e8, ASM Handbook Vol. 2) lasts the
    published life, one of 0.9 S_u lasts 1e3 cycles (the curve's high-stress end, Juvinall and
    Marshek Sec. 8.4), and the life falls as the amplitude rises (no endurance limit)."""
    m_ref = s_ref * INERTIA / R                    # N*mm: M c / I = s_ref
    amp = cycle([(0, m_ref, 0, 0), (0, -m_ref, 0, 0)], curve.ultimate)
    assert amp == pytest.approx(s_ref, rel=1e-12)
    assert curve.cycles(amp) == pytest.approx(n_ref, rel=1e-9)
    assert curve.cycles(0.9 * curve.ultimate) == pytest.approx(1e3, rel=1e-9)
    lives = curve.cycles([0.5 * s_ref, s_ref, 2 * s_ref])
    assert np.all(np.diff(lives) < 0) and curve.cycles(0.0) == np.inf
    assert curve.strength(1e10) < curve.strength(1e9) < curve.strength(n_ref) == s_ref


@pytest.fixture(scope="module")
def b():
    return mech.paper_design("b")


def test_from_a_stress_free_rest_the_cycle_is_half_the_solvers_peak(b):
    """Unloaded, home is stress-free; a move there and back is a cycle 0 -> peak -> 0 at every
    fibre, so each hinge's Goodman amplitude is that of sigma_a = sigma_m = half the solver's
    own peak von Mises stress (`Equilibrium.hinge_stress`), and `peak_for_life` inverts it."""
    poses = np.array([[1.5, 0, 0, 0, 0, 0], [0, -1.0, 0.5, 0.01, 0, 0.02]])
    f = fatigue.fatigue_life(b, poses, load=np.zeros(6))
    assert np.max(f.peak_hinge_stress[:, 0]) < 1e-9           # the rest: stress-free
    peak = f.peak_hinge_stress[:, 1]
    u = fatigue.C17200_TF00.ultimate
    np.testing.assert_allclose(f.hinge_amplitude, (peak / 2) / (1 - peak / 2 / u), rtol=1e-9)
    k = np.unravel_index(np.argmin(f.hinge_life[0]), (6, 2))
    life = f.hinge_life[0][k]
    assert fatigue.peak_for_life(fatigue.C17200_TF00, life) == pytest.approx(peak[0][k],
                                                                              rel=1e-9)
    assert f.life[0] == min(f.hinge_life[0].min(), f.strut_life[0].min())


def test_a_line_out_and_back_as_a_sequence_is_the_single_cycle(b):
    """A trajectory home -> 2 mm along x -> home, counted as one sequence, lasts what the one
    cycle home -> 2 mm -> home lasts."""
    out = np.zeros((5, 6))
    out[:, 0] = [0, 1, 2, 1, 0]
    seq = fatigue.fatigue_life(b, out, cycle="sequence")
    each = fatigue.fatigue_life(b, out[2:3])
    assert seq.life.shape == (1,) and seq.peak_hinge_stress.shape == (1, 5, 6, 2)
    np.testing.assert_allclose(seq.hinge_amplitude, each.hinge_amplitude, rtol=1e-3)


@pytest.mark.heavy   # 43 s in CI: its workspaces compile (the default run stays under 10 minutes)
def test_the_fatigue_limited_workspace_of_b_at_1e9_cycles(b):
    """(b) under its 27 N at 1e9 cycles: the peak hinge stress allowed falls from 574.7 MPa
    (yield / 1.5) to 311 MPa (2 S / (1 + S / S_u), S = 183 MPa at 1e9), and the workspace
    shrinks with it; its stress-limited boundary poses, cycled from home under the load, last
    1e9 cycles within what the rest's own stress moves them (it is not stress-free)."""
    opts = dict(n_theta=4, n_phi=8)
    fw = fatigue.fatigue_limited_workspace(b, 1e9, **opts)
    load = mech.reference.paper_load()
    sw = mech.workspace.stress_limited_workspace(b, load, mech.design.allowable_stress(b), **opts)
    assert fw.allowable == pytest.approx(311.0, abs=0.5)
    assert 0 < float(fw.workspace.volume) < float(sw.volume)
    limited = np.asarray(fw.workspace.stress_limited)
    assert limited.any()
    dirs = np.asarray(sphere_quadrature(4, 8)[0])[limited]
    poses = np.zeros((len(dirs), 6))
    poses[:, :3] = dirs * np.asarray(fw.workspace.radii)[limited, None]
    f = fatigue.fatigue_life(b, poses, load)
    rest = float(np.max(f.peak_hinge_stress[:, 0]))
    # the rest's stress shifts a boundary fibre's amplitude by at most +-rest, so its life
    # by the curve's slope: ((311 / 2 +- rest) / (311 / 2))^(1 / b)
    slack = (1 + 2 * rest / fw.allowable) ** (-1 / fatigue.C17200_TF00.exponent)
    assert np.all(f.life > 1e9 / slack * 0.99) and np.all(f.life < 1e9 * slack * 1.01)


def test_bad_input_is_named(b):
    with pytest.raises(ValueError, match="cycles"):
        fatigue.fatigue_limited_workspace(b, 0.0)
    with pytest.raises(ValueError, match="cycles"):
        fatigue.fatigue_limited_workspace(b, -1e9)
    with pytest.raises(ValueError, match="cycles"):
        fatigue.peak_for_life(fatigue.C17200_TF00, 0.0)
    for cycle in ("each", "sequence"):
        with pytest.raises(ValueError, match=r"poses\[1\]"):
            fatigue.fatigue_life(b, np.array([[0.5, 0, 0, 0, 0, 0], [40.0, 0, 0, 0, 0, 0]]),
                                 cycle=cycle)
    with pytest.raises(ValueError, match="cycle"):
        fatigue.fatigue_life(b, np.zeros((1, 6)), cycle="rainflow")
    with pytest.raises(ValueError, match="poses"):
        fatigue.fatigue_life(b, np.zeros((1, 5)))
    other = mech.Material(youngs_modulus=200e3, poisson_ratio=0.3, yield_strength=500.0)
    with pytest.raises(ValueError, match="hinge_curve"):
        fatigue.curves_for(dataclasses.replace(b, hinge_material=other))
    with pytest.raises(ValueError, match="reference_strength"):
        fatigue.SNCurve("x", ultimate=100.0, reference_strength=95.0, reference_cycles=1e8,
                        source="")
