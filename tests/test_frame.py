"""Published large-deflection benchmarks on the general frame solver."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest
from scipy import integrate, optimize

import mechanism as mech
from mechanism import frame, rotation, section
from mechanism.beams.frame_solve import FRAME_CONFIG as FRAME


L, R_SEC, E = 100.0, 0.5, 200_000.0
G = E / 2.6
SEC = section.circular(R_SEC, 0.3)
EI, GJ = E * float(SEC.inertia_y), G * float(SEC.torsion)

# Mattiasson, "Numerical results from large deflection beam and frame problems analysed by means
# of elliptic integrals", Int. J. Numer. Meth. Engng 17 (1981), Table 1: cantilever under a tip
# load P, horizontal u/L and vertical w/L tip displacements for PL^2/EI = 1, 2, 5, 10.
MATTIASSON = {1: (0.05643, 0.30172), 2: (0.16064, 0.49346), 5: (0.38763, 0.71379),
              10: (0.55500, 0.81061)}


def _cantilever(n, shear=False, bowing=True, sec=SEC):
    nodes = np.stack([np.linspace(0, L, n + 1), np.zeros(n + 1), np.zeros(n + 1)], 1)
    conn = np.stack([np.arange(n), np.arange(1, n + 1)], 1)
    fixed = np.zeros((n + 1, 6), bool)
    fixed[0] = True
    return frame.make_frame(nodes, conn, sec, E, G, mech.BeamModel(shear=shear, bowing=bowing)), fixed


def _tip_load(n, k, bowing=True, sec=SEC, tol=1e-9):
    fr, fixed = _cantilever(n, bowing=bowing, sec=sec)
    forces = np.zeros((n + 1, 3))
    forces[-1, 2] = -k * EI / L**2
    sol = mech.solve_frame(fr, fixed, forces, np.zeros((n + 1, 3)),
                         dataclasses.replace(FRAME, load_steps=10, tol=tol))
    assert bool(sol.converged)
    tip = np.asarray(sol.state.positions[-1])
    return np.array([(L - tip[0]) / L, -tip[2] / L])


def _elastica(k):
    """Tip displacements (u/L, w/L) of the inextensible elastica cantilever under a tip load with
    P L^2 / EI = k, by quadrature. With theta the tangent angle and s0 = sin(theta_tip),
    EI theta'' = -P cos(theta) integrates to theta'^2 = 2 P / EI (s0 - sin(theta)); substituting
    sin(theta) = s0 - v^2 removes the endpoint singularity:
    sqrt(2 k) = int_0^sqrt(s0) 2 dv / sqrt(1 - (s0 - v^2)^2), and w / L is the same integral of
    2 (s0 - v^2) divided by sqrt(2 k); the root moment P x_tip = EI theta'(0) gives
    x_tip / L = sqrt(2 s0 / k)."""
    def integral(s0, weight):
        return integrate.quad(lambda v: 2 * weight(s0 - v * v) / np.sqrt(1 - (s0 - v * v) ** 2),
                              0, np.sqrt(s0), epsabs=1e-12, epsrel=1e-11, limit=200)[0]

    s0 = optimize.brentq(lambda s: integral(s, lambda x: 1.0) - np.sqrt(2 * k), 1e-6, 1 - 1e-4,
                         xtol=1e-15)
    return np.array([1 - np.sqrt(2 * s0 / k), integral(s0, lambda x: x) / np.sqrt(2 * k)])


def test_elastica_quadrature_reproduces_mattiasson():
    # The independent quadrature above against the published table (5 decimals).
    for k, ref in MATTIASSON.items():
        np.testing.assert_allclose(_elastica(k), ref, atol=6e-6)


@pytest.fixture(scope="module")
def cantilever_errors():
    return {n: {k: _tip_load(n, k) - np.array(ref) for k, ref in MATTIASSON.items()}
            for n in (4, 16)}


def test_mattiasson_cantilever(cantilever_errors):
    # Shear-rigid elements against the elliptic-integral solution at every load: 4 elements within
    # 1e-3 L, 16 within 1e-4 L (what is left there is mostly the axial stretch, P L / EA ~ 6e-5 L
    # at PL^2/EI = 10, which the inextensible elastica leaves out).
    for n, bound in ((4, 1e-3), (16, 1e-4)):
        for k, err in cantilever_errors[n].items():
            assert np.all(np.abs(err) < bound), (n, k, err)


@pytest.mark.slow
@pytest.mark.parametrize("bowing, low, high", [(True, 3.4, 4.7), (False, 1.8, 2.3)])
def test_mattiasson_convergence_rate(bowing, low, high):
    # A chord of an arc with turn theta is shorter than the arc by L theta^2 / 24 + O(theta^4):
    # the plain corotational element charges that as axial strain, an O(h^2) error; the bowing
    # term takes the h^2 part exactly, leaving O(h^4). Measured on an axially stiff section
    # (area x 100: the stretch floor drops to ~1e-7 L) against the quadrature elastica.
    stiff = SEC._replace(area=SEC.area * 100)
    for k in (2, 5, 10):
        ref = _elastica(k)
        e = [np.abs(_tip_load(n, k, bowing, stiff, tol=1e-7) - ref)[1] for n in (2, 4, 8)]
        rates = np.log2([e[0] / e[1], e[1] / e[2]])
        assert np.all((rates > low) & (rates < high)), (k, rates)


def _roll_up(n, bowing):
    fr, fixed = _cantilever(n, bowing=bowing)
    moments = np.zeros((n + 1, 3))
    moments[-1, 1] = -2 * np.pi * EI / L  # M = 2 pi EI / L rolls the beam into a full circle
    sol = mech.solve_frame(fr, fixed, np.zeros((n + 1, 3)), moments,
                         dataclasses.replace(FRAME, load_steps=20, tol=1e-8))
    assert bool(sol.converged)
    return sol


@pytest.mark.parametrize("bowing, low, high", [(True, 14.0, 18.0), (False, 3.5, 4.5)])
def test_end_moment_rolls_into_a_circle(bowing, low, high):
    # Analytic: a circle of radius L / (2 pi); the tip returns to the root with its rotation at
    # 2 pi (the identity); the node halfway is a diameter L / pi from the root. The error of the
    # diameter falls as h^4 with the bowing term, h^2 without (see the Mattiasson rates).
    diameters = []
    for n in (8, 16):
        sol = _roll_up(n, bowing)
        tip = np.asarray(sol.state.positions[-1])
        assert np.linalg.norm(tip) < 1e-9 * L
        np.testing.assert_allclose(sol.state.rotations[-1], np.eye(3), atol=1e-9)
        diameters.append(np.linalg.norm(np.asarray(sol.state.positions[n // 2])))
    errors = np.abs(np.array(diameters) - L / np.pi)
    assert errors[1] < 0.01 * L / np.pi and low < errors[0] / errors[1] < high


def _helix_reference(moment):
    """A cantilever under an end moment fixed in space: the internal moment is M everywhere, the
    centreline a helix about M and the triads R(s) = exp(s [M/EI]x) exp(s c tau [e1]x), with
    tau = M . e1 and c = 1/GJ - 1/EI (solution of R' = R [C^-1 R^T M]x for C = diag(GJ, EI, EI))."""
    w = moment / EI
    wn = np.linalg.norm(w)
    axis = w / wn
    t0 = np.array([1.0, 0.0, 0.0])
    par = t0 @ axis
    perp = t0 - par * axis
    tip = par * axis * L + np.sin(wn * L) / wn * perp + (1 - np.cos(wn * L)) / wn * np.cross(axis, perp)
    twist = L * (1 / GJ - 1 / EI) * (moment @ t0)
    rot = np.asarray(rotation.exp_so3(jnp.asarray(L * w))) @ np.asarray(
        rotation.exp_so3(jnp.asarray(twist * t0)))
    return tip, rot


def test_bending_torsion_helix():
    moment = np.array([0.5, 0.0, 1.0]) / np.sqrt(1.25) * np.pi * EI / L
    tip_ref, rot_ref = _helix_reference(moment)
    errors = []
    for n in (8, 16):
        fr, fixed = _cantilever(n)
        moments = np.zeros((n + 1, 3))
        moments[-1] = moment
        sol = mech.solve_frame(fr, fixed, np.zeros((n + 1, 3)), moments,
                             dataclasses.replace(FRAME, load_steps=20, tol=1e-8))
        assert bool(sol.converged)
        errors.append((np.linalg.norm(np.asarray(sol.state.positions[-1]) - tip_ref),
                       np.abs(np.asarray(sol.state.rotations[-1]) - rot_ref).max()))
    (p8, r8), (p16, r16) = errors
    assert p16 < 2e-3 * L and r16 < 5e-4
    assert 3.5 < p8 / p16 < 4.5 and 3.5 < r8 / r16 < 4.5


def test_small_load_matches_linear_theory_with_shear():
    # Linear limit, Timoshenko elements: tip deflection F L^3/(3EI) + F L/(kappa G A), exact for
    # any mesh of the exact linear element.
    fr, fixed = _cantilever(4, shear=True)
    forces = np.zeros((5, 3))
    forces[-1, 2] = -1e-6 * EI / L**2
    sol = mech.solve_frame(fr, fixed, forces, np.zeros((5, 3)), dataclasses.replace(FRAME, tol=1e-16))
    f = 1e-6 * EI / L**2
    expected = f * L**3 / (3 * EI) + f * L / (float(SEC.shear_factor_z) * G * float(SEC.area))
    assert -float(sol.state.positions[-1, 2]) == pytest.approx(expected, rel=1e-6)


# The 45-degree bend of Bathe and Bolourchi, "Large displacement analysis of three-dimensional beam
# structures", Int. J. Numer. Meth. Engng 14 (1979): a 45-degree arc of radius 100 in, 1 in square
# section, E = 1e7 psi, G = 5e6 psi (J = 1/6 in^4, shear factor 5/6 as in the benchmark's later
# uses), clamped at one end, a fixed-direction tip force normal to the arc's plane. The arc starts
# at the origin along y and bends towards +x (centre (100, 0, 0)): the tip is at (29.29, 70.71, 0).
# Tip positions (in) of Simo and Vu-Quoc, "A three-dimensional finite-strain rod model. Part II",
# Comput. Methods Appl. Mech. Engrg 58 (1986), Table 1 (8 elements), at 300, 450 and 600 lb; and
# Bathe and Bolourchi's own at 600 lb, (15.9, 47.2, 53.4) (their tip displacement
# (-13.4, -23.5, 53.4), as quoted in kynema's documentation of the benchmark).
SIMO_VU_QUOC = {300.0: (22.33, 58.84, 40.08), 450.0: (18.62, 52.32, 48.39),
                600.0: (15.79, 47.23, 53.37)}
BATHE_BOLOURCHI_600 = (15.9, 47.2, 53.4)
SQUARE = section.Section(*(jnp.asarray(v, jnp.float64) for v in
                           (1.0, 1 / 12, 1 / 12, 1 / 6, 5 / 6, 5 / 6, np.sqrt(0.5))))


def _bend_tip(n, load, config):
    angle = np.linspace(0, np.pi / 4, n + 1)
    nodes = np.stack([100 * (1 - np.cos(angle)), 100 * np.sin(angle), np.zeros(n + 1)], 1)
    conn = np.stack([np.arange(n), np.arange(1, n + 1)], 1)
    fr = frame.make_frame(nodes, conn, SQUARE, 1e7, 5e6)
    fixed = np.zeros((n + 1, 6), bool)
    fixed[0] = True
    forces = np.zeros((n + 1, 3))
    forces[-1, 2] = load
    sol = mech.solve_frame(fr, fixed, forces, np.zeros((n + 1, 3)), config)
    assert bool(sol.converged) and int(sol.result) == 0, (n, load, int(sol.result))
    return np.asarray(sol.state.positions[-1])


def test_45_degree_bend_with_load_steps_as_a_user_asks():
    # Load steps asked for the obvious way, the mechanism's defaults otherwise (closed-form
    # tangent, adaptive refresh, the line search on): with a monotone line search this stalled
    # (LINE_SEARCH_STALLED after 240 iterations, the tip at (28.1, 68.6, 18.1) for 600 lb).
    config = mech.SolverConfig(load_steps=6)
    tips = {n: {p: _bend_tip(n, p, config) for p in SIMO_VU_QUOC} for n in (4, 8, 16)}
    for p, ref in SIMO_VU_QUOC.items():
        # Converging with the mesh: each halving of the elements at least halves the change.
        d1 = np.abs(tips[8][p] - tips[4][p]).max()
        d2 = np.abs(tips[16][p] - tips[8][p]).max()
        assert d2 < 0.5 * d1, (p, d1, d2)
        # Within 0.15 in (0.2 % of the 78.5 in arc) of Simo and Vu-Quoc's 8 elements.
        np.testing.assert_allclose(tips[16][p], ref, atol=0.15, err_msg=str(p))
    # Bathe and Bolourchi's 600 lb tip (three significant digits).
    np.testing.assert_allclose(tips[16][600.0], BATHE_BOLOURCHI_600, atol=0.25)
    # Full Newton (a fresh tangent every iteration) with the line search on.
    always = mech.SolverConfig(refresh="always", load_steps=6, max_iterations=40)
    np.testing.assert_allclose(_bend_tip(8, 600.0, always), tips[8][600.0], atol=1e-6)


@pytest.mark.parametrize("load", [60.0, 600.0])
def test_straight_cantilever_large_oblique_tip_force(load):
    # The bend's section as a straight 100 in cantilever along x under a tip force normal to it,
    # oblique to the section axes (0, 0.6, 0.8): a square section bends alike about any axis, so
    # the tip follows the planar elastica of P L^2 / EI in that plane (the quadrature above,
    # itself checked against Mattiasson's table; left out: the axial and shear strains,
    # P/EA and P/(kappa G A) ~ 1e-4 in). With SolverConfig(load_steps=6) a monotone line search
    # stalled here too (LINE_SEARCH_STALLED, tip at 7.5 in of the 22.7 in for 60 lb).
    n, length, ei = 16, 100.0, 1e7 / 12
    nodes = np.stack([np.linspace(0, length, n + 1), np.zeros(n + 1), np.zeros(n + 1)], 1)
    conn = np.stack([np.arange(n), np.arange(1, n + 1)], 1)
    fr = frame.make_frame(nodes, conn, SQUARE, 1e7, 5e6)
    fixed = np.zeros((n + 1, 6), bool)
    fixed[0] = True
    direction = np.array([0.0, 0.6, 0.8])
    forces = np.zeros((n + 1, 3))
    forces[-1] = load * direction
    sol = mech.solve_frame(fr, fixed, forces, np.zeros((n + 1, 3)), mech.SolverConfig(load_steps=6))
    assert bool(sol.converged) and int(sol.result) == 0
    tip = np.asarray(sol.state.positions[-1])
    u, w = _elastica(load * length**2 / ei)
    np.testing.assert_allclose(tip, [length * (1 - u), *(w * length * direction[1:])], atol=0.05)
