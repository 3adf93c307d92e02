"""Dynamics: consistent masses, natural frequencies and their derivatives, the platform's FRF.

References (independent of the code under test): Euler-Bernoulli cantilever frequencies
beta_n L = 1.8751, 4.6941, 7.8548 (e.g. Blevins, "Formulas for Natural Frequency and Mode
Shape", 1979, table 8-1); the Timoshenko simply supported beam's closed-form frequency equation
(Timoshenko 1921; Han, Benaroya & Wei, J. Sound Vib. 225, 1999, eq. 60); geometric masses and a
disc's inertia by quadrature; finite differences for the derivatives; the platform stiffness of
the static condensation (`stiffness_at`) for the FRF's static limit.
"""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import beam, frame, modes, section
from mechanism.mass import platform_mass
from mechanism.units import KG


STEEL = {"youngs_modulus": 2.0e5, "shear_modulus": 2.0e5 / 2.6, "density": 7.85e-9}
EULER_BERNOULLI = mech.BeamModel(shear=False, rotary_inertia=False)


def _beam(n, length, radius, model, clamp, density=STEEL["density"]):
    """A straight beam along x of n equal elements (`beam.linear_stiffness`, the tangent at rest,
    and `beam.consistent_mass`, assembled here); its tangent and mass with the dofs in `clamp`
    (a function of the node count giving the dofs held) removed."""
    sec = section.circular(radius, 0.3)
    e, g = STEEL["youngs_modulus"], STEEL["shear_modulus"]
    ke = beam.linear_stiffness(sec, length / n, e, g, model.shear)
    me = beam.consistent_mass(sec, length / n, density, e, g, model)
    size = 6 * (n + 1)
    dofs = 6 * np.arange(n)[:, None] + np.arange(12)[None, :]
    rows, cols = dofs[:, :, None], dofs[:, None, :]
    k = jnp.zeros((size, size)).at[rows, cols].add(jnp.broadcast_to(ke, (n, 12, 12)))
    m = jnp.zeros((size, size)).at[rows, cols].add(jnp.broadcast_to(me, (n, 12, 12)))
    keep = np.setdiff1d(np.arange(size), clamp(n + 1))
    return k[np.ix_(keep, keep)], m[np.ix_(keep, keep)]


def _planar(held_at_ends):
    """Clamps for x-y plane bending only (uy, rz free): every node's ux, uz, rx, ry held, plus
    `held_at_ends` (dof indices 1 uy, 5 rz) at the first and last nodes."""
    def clamp(nodes):
        out = [6 * i + d for i in range(nodes) for d in (0, 2, 3, 4)]
        for node, dofs in held_at_ends.items():
            index = node % nodes
            out += [6 * index + d for d in dofs]
        return np.array(sorted(out))

    return clamp


def _hz(k, m, n):
    return np.asarray(modes.hertz(modes.eigenmodes(k, m, n)[0]))


def test_cantilever_converges_to_euler_bernoulli():
    # Classical Euler-Bernoulli theory (no shear, no rotary inertia), steel rod 100 mm x r 0.5 mm;
    # beta_n L = 1.8751, 4.6941, 7.8548 to the digits of Blevins' table 8-1 (1.87510407,
    # 4.69409113, 7.85475744).
    length, radius = 100.0, 0.5
    scale = np.sqrt(STEEL["youngs_modulus"] * radius**2 / 4 / STEEL["density"])  # sqrt(EI/rhoA)
    beta = np.array([1.87510407, 4.69409113, 7.85475744])
    exact = beta**2 / (2 * np.pi * length**2) * scale
    clamp = _planar({0: (1, 5)})
    found = []
    for n in (2, 4, 8, 16, 32):
        k, m = _beam(n, length, radius, EULER_BERNOULLI, clamp)
        found.append(_hz(k, m, 3))
    errors = np.array(found) / exact - 1
    assert np.all(errors > -1e-9), errors           # consistent masses converge from above
    assert np.all(errors[-1] < 5e-6), errors
    assert np.all(errors[2:-1] < errors[1:-2] / 12), errors   # as h^4: 16x per halving
    # the rounded values within their 5 digits
    np.testing.assert_allclose(np.sqrt(found[-1] * 2 * np.pi * length**2 / scale),
                               [1.8751, 4.6941, 7.8548], atol=5e-5)


def _timoshenko_simply_supported(n_mode, length, radius, nu=0.3):
    """The lower root of (rho^2 I / (kappa G)) w^4 - (rho A + rho I k^2 (1 + E / (kappa G))) w^2
    + E I k^4 = 0, k = n pi / L: the Timoshenko simply supported beam, Hz."""
    e, g, rho = STEEL["youngs_modulus"], STEEL["shear_modulus"], STEEL["density"]
    kappa = 6 * (1 + nu) / (7 + 6 * nu)
    a, i = np.pi * radius**2, np.pi * radius**4 / 4
    k = n_mode * np.pi / length
    roots = np.roots([rho**2 * i / (kappa * g), -(rho * a + rho * i * k**2 * (1 + e / (kappa * g))),
                      e * i * k**4])
    return np.sqrt(np.min(roots.real)) / (2 * np.pi)


def test_timoshenko_beam_shear_and_rotary_inertia_lower_the_frequencies_by_the_known_amount():
    # A stubby simply supported rod (L / r = 10): shear and rotary inertia lower its first three
    # bending frequencies by 4 %, 14 % and 26 % against Euler-Bernoulli (pi^2 n^2 / L^2 ...).
    length, radius = 20.0, 2.0
    clamp = _planar({0: (1,), -1: (1,)})
    scale = np.sqrt(STEEL["youngs_modulus"] * radius**2 / 4 / STEEL["density"])
    euler = np.array([(n * np.pi / length) ** 2 * scale / (2 * np.pi) for n in (1, 2, 3)])
    timoshenko = np.array([_timoshenko_simply_supported(n, length, radius) for n in (1, 2, 3)])
    errors = []
    for n in (16, 32, 64, 128):
        k, m = _beam(n, length, radius, mech.BeamModel(), clamp)
        ours = _hz(k, m, 3)
        errors.append(ours / timoshenko - 1)
    errors = np.array(errors)
    # from above, as h^2 (the element's static shape functions miss the shear of the rotary
    # inertia's distributed moment): 4x per halving, 1e-5 .. 8e-5 at 128 elements
    assert np.all(errors > 0) and np.all(errors[1:] < errors[:-1] / 3.5), errors
    assert np.all(errors[-1] < 1e-4), errors
    k, m = _beam(32, length, radius, EULER_BERNOULLI, clamp)
    np.testing.assert_allclose(_hz(k, m, 3), euler, rtol=1e-5)
    lowered = 1 - timoshenko / euler
    assert 0.03 < lowered[0] and lowered[2] > 0.2, lowered      # a case where it matters
    np.testing.assert_allclose(1 - ours / euler, lowered, atol=1e-4)


def test_free_free_beam_has_six_rigid_body_modes():
    # A free beam inclined in space, through `frame` (its tangent and the consistent masses
    # turned into global axes): six zero frequencies, then the first elastic one, the same as
    # the straight beam along x.
    n, length, radius = 8, 50.0, 1.0
    direction = np.array([1.0, 2.0, -0.5]) / np.linalg.norm([1.0, 2.0, -0.5])
    nodes = np.linspace(0.0, length, n + 1)[:, None] * direction
    conn = np.stack([np.arange(n), np.arange(1, n + 1)], 1)
    for model in (mech.BeamModel(), EULER_BERNOULLI):
        f = frame.make_frame(nodes, conn, section.circular(radius, 0.3), STEEL["youngs_modulus"],
                             STEEL["shear_modulus"], model, density=STEEL["density"])
        state = frame.rest_state(f)
        lam = np.asarray(modes.eigenmodes(frame.assemble_tangent(f, state),
                                          frame.assemble_mass(f, state), 8)[0])
        assert np.all(np.abs(lam[:6]) < 1e-8 * lam[6]), lam
        k, m = _beam(n, length, radius, model, lambda count: np.array([], int))
        np.testing.assert_allclose(lam[6:], np.asarray(modes.eigenmodes(k, m, 8)[0])[6:],
                                   rtol=1e-9)


def test_mass_matrix_holds_the_geometric_mass():
    # A rigid translation of every node of the mechanism: u^T M u is the mass of six limbs
    # (two beryllium-bronze hinges, an aluminium strut), the platform disc and the payload.
    d = mech.paper_design("a")
    eq = mech.solve_forward(d, mech.rigid_ik(d, np.zeros(6))[0])
    k, m, _ = modes.mechanism_matrices(d, eq, payload_kg=2.752)
    hinge = np.pi * float(d.hinge_radius) ** 2 * float(d.hinge_length) * 8250e-12
    strut = np.pi * float(d.strut_radius) ** 2 * float(d.strut_length) * 2700e-12
    plate = np.pi * float(d.platform_radius) ** 2 * float(d.platform_thickness) * 2700e-12
    expected = 6 * (2 * hinge + strut) + plate + 2.752 * KG
    for axis in range(3):
        u = np.zeros(m.shape[0])
        u[axis::6] = 1.0
        np.testing.assert_allclose(u @ np.asarray(m) @ u, expected, rtol=1e-12)
        assert np.max(np.abs(np.asarray(k) @ u)) < 1e-6     # a rigid translation stores nothing


def test_platform_inertia_is_the_discs():
    # Quadrature of rho * integral (|x|^2 I - x x^T) dV over the disc (Gauss-Legendre in r, z;
    # uniform in theta), turned by a rotation, against platform_mass.
    d = dataclasses.replace(mech.paper_design("b"), platform_thickness=7.0)
    r, t, rho = float(d.platform_radius), 7.0, float(d.strut_material.density)
    xr, wr = np.polynomial.legendre.leggauss(12)
    xz, wz = np.polynomial.legendre.leggauss(6)
    radii, heights = 0.5 * r * (xr + 1), 0.5 * t * xz
    theta = np.linspace(0, 2 * np.pi, 64, endpoint=False)
    rr, tt, zz = np.meshgrid(radii, theta, heights, indexing="ij")
    w = (0.5 * r * wr)[:, None, None] * (2 * np.pi / 64) * (0.5 * t * wz)[None, None, :] * rr
    pts = np.stack([rr * np.cos(tt), rr * np.sin(tt), zz], -1).reshape(-1, 3)
    w = rho * np.broadcast_to(w, rr.shape).reshape(-1)
    inertia = np.einsum("p,pk,pk->", w, pts, pts) * np.eye(3) - np.einsum("p,pi,pj->ij", w, pts, pts)
    rot = np.asarray(mech.rotation.euler_to_matrix(jnp.array([0.3, -0.2, 0.5])))
    got = np.asarray(platform_mass(d, jnp.asarray(rot), payload_kg=1.0))
    np.testing.assert_allclose(got[3:, 3:], rot @ inertia @ rot.T, rtol=1e-10)
    np.testing.assert_allclose(np.diag(got[:3, :3]), np.sum(w) + 1.0 * KG, rtol=1e-12)


def test_repeated_pair_derivative_is_exact_for_a_symmetric_function():
    # A cantilever of circular section bends alike in both planes: its first frequency is a
    # repeated pair. Without rotary inertia and shear, K scales as r^4 and M as r^2, so every
    # bending frequency is exactly proportional to r: d f / d r = f / r. The pair's smooth minimum
    # (a symmetric function) has that derivative; one eigenvalue alone has none (basis-dependent).
    def clamp(nodes):
        return np.arange(6)

    def pair(radius):
        k, m = _beam(6, 60.0, radius, EULER_BERNOULLI, clamp)
        return modes.smooth_min(modes.hertz(modes.eigenmodes(k, m, 2)[0]), temperature=0.5)

    radius = 0.8
    f = _hz(*_beam(6, 60.0, radius, EULER_BERNOULLI, clamp), 2)
    assert abs(f[1] / f[0] - 1) < 1e-10, f                       # the pair is repeated
    grad = float(jax.grad(pair)(radius))
    np.testing.assert_allclose(grad, f[0] / radius, rtol=1e-8)
    h = 1e-2   # the pair is linear in r: a large step has no truncation error, little round-off
    fd = (float(pair(radius + h)) - float(pair(radius - h))) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-7)
    assert np.isfinite(grad)
