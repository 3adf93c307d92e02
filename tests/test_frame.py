"""Published large-deflection benchmarks on the general frame solver."""

import jax.numpy as jnp
import numpy as np
import pytest

from mechanism import equilibrium as eq, frame, rotation, section


L, R_SEC, E = 100.0, 0.5, 200_000.0
G = E / 2.6
SEC = section.circular(R_SEC, 0.3)
EI, GJ = E * float(SEC.inertia_y), G * float(SEC.torsion)

# Mattiasson, "Numerical results from large deflection beam and frame problems analysed by means
# of elliptic integrals", Int. J. Numer. Meth. Engng 17 (1981), Table 1: cantilever under a tip
# load P, horizontal u/L and vertical w/L tip displacements for PL^2/EI = 1, 2, 5, 10.
MATTIASSON = {1: (0.05643, 0.30172), 2: (0.16064, 0.49346), 5: (0.38763, 0.71379),
              10: (0.55500, 0.81061)}


def _cantilever(n, shear=False):
    nodes = np.stack([np.linspace(0, L, n + 1), np.zeros(n + 1), np.zeros(n + 1)], 1)
    conn = np.stack([np.arange(n), np.arange(1, n + 1)], 1)
    fixed = np.zeros((n + 1, 6), bool)
    fixed[0] = True
    return frame.make_frame(nodes, conn, SEC, E, G, shear=shear), fixed


def _tip_load(n, k):
    fr, fixed = _cantilever(n)
    forces = np.zeros((n + 1, 3))
    forces[-1, 2] = -k * EI / L**2
    sol = eq.solve_frame(fr, fixed, forces, np.zeros((n + 1, 3)),
                         eq.SolverConfig(load_steps=10, tol=1e-9))
    assert bool(sol.converged)
    tip = np.asarray(sol.state.positions[-1])
    return np.array([(L - tip[0]) / L, -tip[2] / L])


@pytest.fixture(scope="module")
def cantilever_errors():
    return {n: {k: _tip_load(n, k) - np.array(ref) for k, ref in MATTIASSON.items()}
            for n in (4, 8, 16)}


def test_mattiasson_cantilever(cantilever_errors):
    # 16 shear-rigid elements: within 5e-4 L of the elliptic-integral solution at every load.
    for k, err in cantilever_errors[16].items():
        assert np.all(np.abs(err) < 5e-4), (k, err)


def test_mattiasson_converges_quadratically(cantilever_errors):
    # The corotational element's chord approximation of the curved centreline: error O(h^2).
    for k in (2, 5, 10):
        e = [np.abs(cantilever_errors[n][k][1]) for n in (4, 8, 16)]
        rates = np.log2([e[0] / e[1], e[1] / e[2]])
        assert np.all((rates > 1.7) & (rates < 2.4)), (k, rates)


def _roll_up(n):
    fr, fixed = _cantilever(n)
    moments = np.zeros((n + 1, 3))
    moments[-1, 1] = -2 * np.pi * EI / L  # M = 2 pi EI / L rolls the beam into a full circle
    sol = eq.solve_frame(fr, fixed, np.zeros((n + 1, 3)), moments,
                         eq.SolverConfig(load_steps=20, tol=1e-8))
    assert bool(sol.converged)
    return sol


def test_end_moment_rolls_into_a_circle():
    # Analytic: a circle of radius L / (2 pi); the tip returns to the root with its rotation at
    # 2 pi (the identity); the node halfway is a diameter L / pi from the root.
    diameters = []
    for n in (8, 16):
        sol = _roll_up(n)
        tip = np.asarray(sol.state.positions[-1])
        assert np.linalg.norm(tip) < 1e-9 * L
        np.testing.assert_allclose(sol.state.rotations[-1], np.eye(3), atol=1e-9)
        diameters.append(np.linalg.norm(np.asarray(sol.state.positions[n // 2])))
    errors = np.abs(np.array(diameters) - L / np.pi)
    assert errors[1] < 0.01 * L / np.pi and 3.5 < errors[0] / errors[1] < 4.5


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
        sol = eq.solve_frame(fr, fixed, np.zeros((n + 1, 3)), moments,
                             eq.SolverConfig(load_steps=20, tol=1e-8))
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
    sol = eq.solve_frame(fr, fixed, forces, np.zeros((5, 3)), eq.SolverConfig(tol=1e-16))
    f = 1e-6 * EI / L**2
    expected = f * L**3 / (3 * EI) + f * L / (float(SEC.shear_factor_z) * G * float(SEC.area))
    assert -float(sol.state.positions[-1, 2]) == pytest.approx(expected, rel=1e-6)
