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
from mechanism.compliant.mass import platform_mass
from mechanism.core.units import KG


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
    # the closed-form values, rounded to 5 digits, within those digits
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
        matrices = jax.jit(lambda s, f=f: (   # the closed-form tangent: exact at rest
            frame.assemble_tangent(f, s, frame.element_kinematics(f, s), exact=False),
            frame.assemble_mass(f, s)))
        lam = np.asarray(modes.eigenmodes(*matrices(state), 8)[0])
        assert np.all(np.abs(lam[:6]) < 1e-8 * lam[6]), lam
        k, m = _beam(n, length, radius, model, lambda count: np.array([], int))
        np.testing.assert_allclose(lam[6:], np.asarray(modes.eigenmodes(k, m, 8)[0])[6:],
                                   rtol=1e-9)


def test_mass_matrix_holds_the_geometric_mass():
    # A rigid translation of every node of the mechanism: u^T M u is the mass of six limbs
    # (two beryllium-bronze hinges, an aluminium strut), the platform disc and the payload.
    d = mech.paper_design("a")
    eq = mech.solve_forward(d, mech.rigid_ik(d, np.zeros(6))[0])
    k, m, _ = jax.jit(modes.mechanism_matrices)(d, eq, 2.752)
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


LOAD = mech.reference.paper_load()      # the paper's 27 N along -z, N and N*mm
PAYLOAD_KG = 27.0 / 9.81                # the same 27 N read as a payload's weight: 2.752 kg


def _home(layout):
    d = mech.paper_design(layout)
    return d, mech.rigid_ik(d, np.zeros(6))[0]


def test_a_and_b_have_the_same_frequencies_at_home():
    # At home the two layouts are the same geometry with the sliders clamped (their directions
    # do not enter): the same twelve frequencies, unloaded and with the payload under its load.
    (a, sa), (b, sb) = _home("a"), _home("b")
    for load, payload in ((None, 0.0), (LOAD, PAYLOAD_KG)):
        fa = np.asarray(modes.solve_modes(a, sa, load, payload).frequencies_hz)
        fb = np.asarray(modes.solve_modes(b, sb, load, payload).frequencies_hz)
        np.testing.assert_allclose(fa, fb, rtol=1e-9)
        assert fa[0] == pytest.approx(fa[1], rel=1e-9)          # the lateral pair


def test_first_twelve_frequencies_match_opensees():
    # The same model in OpenSees (elasticBeamColumn, Corotational, -cMass: Euler-Bernoulli
    # without rotary inertia, mechanism.PLAIN_COROTATIONAL here), its eigenvalue analysis at the
    # same equilibrium: within 1 % (the bar), at home and at a loaded pose with the payload.
    from helpers import need_fe_code

    from mechanism import fe
    need_fe_code(fe.opensees_available(), "openseespy (with libblas3/liblapack3)")
    d, home = _home("a")
    loaded = np.asarray(mech.rigid_ik(d, np.array([1.0, 0.5, 0.0, 0.0, 0.0, 0.0]))[0])
    for inputs, load, payload in ((home, None, 0.0), (home, LOAD, PAYLOAD_KG),
                                  (loaded, LOAD, PAYLOAD_KG)):
        ours = modes.solve_modes(d, inputs, load, payload, model=mech.PLAIN_COROTATIONAL)
        theirs = fe.opensees_modes(d, np.asarray(inputs), load, payload)
        assert bool(ours.converged) and theirs.converged
        np.testing.assert_allclose(np.asarray(ours.frequencies_hz), theirs.frequencies_hz,
                                   rtol=1e-2)
        # measured: 5e-6 at home, 1.3e-4 loaded (OpenSees turns the masses by the initial frames)
        assert np.max(np.abs(np.asarray(ours.frequencies_hz) / theirs.frequencies_hz - 1)) < 1e-3


def test_frequency_response_at_zero_is_the_platform_compliance():
    # The FRF's static limit against the platform stiffness of the static condensation
    # (`stiffness_at`, an independent route through the tangent), and below resonance against
    # the direct solve (K - w^2 M)^-1 of the full system.
    d, home = _home("b")
    m = modes.solve_modes(d, home, LOAD, PAYLOAD_KG)
    h = np.asarray(modes.frequency_response(m, np.array([1e-3, 0.5 * float(m.frequencies_hz[0])]),
                                            damping=1e-9))
    k = np.asarray(mech.stiffness_at(d, m.equilibrium))
    # (the compliance comes from every eigenpair: its zeros are round-off, 6e-12 of the largest)
    np.testing.assert_allclose(h[0].real, np.linalg.inv(k), rtol=1e-7, atol=1e-10 * np.abs(
        np.linalg.inv(k)).max())
    k_full, m_full, _ = jax.jit(modes.mechanism_matrices)(d, m.equilibrium, PAYLOAD_KG)
    keep = np.arange(6 * (1 + 6 * (2 * d.elements_per_hinge + d.elements_per_strut - 1)))
    kk, mm = np.asarray(k_full)[np.ix_(keep, keep)], np.asarray(m_full)[np.ix_(keep, keep)]
    w = 2 * np.pi * 0.5 * float(m.frequencies_hz[0])
    direct = np.linalg.inv(kk - w**2 * mm)[:6, :6]
    np.testing.assert_allclose(h[1].real, direct, rtol=1e-3, atol=1e-4 * np.abs(direct).max())


def test_stiff_actuators_approach_clamped_sliders_and_soft_ones_lower_the_modes():
    d, home = _home("a")
    clamped = np.asarray(modes.solve_modes(d, home).frequencies_hz)
    stiff = np.asarray(modes.solve_modes(d, home, actuator_stiffness=1e9, slider_kg=0.2)
                       .frequencies_hz)
    soft = np.asarray(modes.solve_modes(d, home, actuator_stiffness=50.0, slider_kg=0.2)
                      .frequencies_hz)
    np.testing.assert_allclose(stiff, clamped, rtol=1e-4)
    assert np.all(soft <= clamped * (1 + 1e-9)) and soft[0] < 0.9 * clamped[0]


def test_bad_modal_input_is_refused():
    d, home = _home("a")
    no_density = dataclasses.replace(d, hinge_material=mech.Material(1.3e5, 0.3, 862.0))
    with pytest.raises(ValueError, match="density is not given"):
        modes.solve_modes(no_density, home)
    with pytest.raises(ValueError, match="n_modes"):
        modes.solve_modes(d, home, n_modes=0)
    with pytest.raises(ValueError, match="payload_kg"):
        modes.solve_modes(d, home, payload_kg=-1.0)
    with pytest.raises(ValueError, match="slider_kg needs actuator_stiffness"):
        modes.solve_modes(d, home, slider_kg=0.1)
    with pytest.raises(ValueError, match="actuator_stiffness"):
        modes.solve_modes(d, home, actuator_stiffness=0.0)
    m = modes.solve_modes(d, home)
    with pytest.raises(ValueError, match="damping"):
        modes.frequency_response(m, np.array([10.0]), damping=0.0)
    # a solve that did not converge says so, and its modes too
    short = modes.solve_modes(d, home, load=[0.0, 0.0, -27.0, 0.0, 0.0, 0.0],
                              config=mech.SolverConfig(max_iterations=1))
    assert not bool(short.converged) and int(short.result) & mech.Result.MAX_ITERATIONS
    # an equilibrium outside physics (1e6 N pushes the platform through its base: at XLA's
    # default flags Newton converges there, 164 mm down) is flagged, and its modes carry the
    # flags: never a plain "successful"
    far = modes.solve_modes(d, home, load=[0.0, 0.0, -1e6, 0.0, 0.0, 0.0])
    assert not bool(far.successful)
    assert int(far.result) & int(far.equilibrium.result) == int(far.equilibrium.result) != 0


def test_mode_shapes_say_which_modes_are_the_platforms():
    d, home = _home("a")
    m = modes.solve_modes(d, home, LOAD, PAYLOAD_KG)
    share = np.asarray(m.platform_participation)
    assert np.all((share >= 0) & (share <= 1 + 1e-12))
    assert share[0] > 0.95 and share[1] > 0.95      # with a payload, the lateral pair is the platform's
    shapes = np.asarray(m.nodal_shapes)
    np.testing.assert_allclose(np.max(np.linalg.norm(shapes[..., :3], axis=-1), axis=(1, 2)), 1.0)
    np.testing.assert_array_equal(shapes[:, :, 0], 0.0)          # clamped sliders do not move
    # the platform ends move with the platform: dx + dphi x lever
    p = np.asarray(m.platform_shapes)
    assert np.abs(p[0, :2]).max() > 0.5                          # a lateral mode


def _lowest(params):
    design, inputs, load, payload = params
    f = modes.solve_modes(design, inputs, load, payload, n_modes=4).frequencies_hz
    return modes.smooth_min(f, temperature=1.0)


@pytest.mark.slow
@pytest.mark.heavy
def test_frequency_gradients_match_finite_differences():
    # d/d(every design field, the inputs, the load, the payload) of the smooth minimum of the
    # lowest frequencies (Hz), reverse mode through the equilibrium's implicit derivatives and
    # the eigenvalue rule, against central differences of separate solves
    # (mechanism.core.gradcheck):
    # at home under the load with the payload, where the lowest pair is repeated.
    from mechanism import gradcheck
    d, home = _home("a")
    for inputs, payload in ((home, PAYLOAD_KG),):
        params = (d, jnp.asarray(inputs), jnp.asarray(LOAD), jnp.asarray(payload))
        report = gradcheck.check_gradients(_lowest, params, floor=1e-6, steps=(1e-3, 1e-4),
                                           orders=(4,))
        name, worst = gradcheck.worst(report)
        assert worst.error < 1e-5, (name, worst)
        moved = {k: abs(v.ad) for k, v in report.items()}
        assert moved["0.hinge_radius"] > 1.0 and moved["3"] > 0.0, moved   # they move it
        assert len(report) >= 20, sorted(report)                 # every design field, and more


def test_frequency_map_holds_the_first_frequency_of_each_point():
    # A 3 x 3 map of (b) with the payload: each point's first frequency is that of the inverse
    # equilibrium there (the loaded platform held on the pose); the figure draws.
    d, _ = _home("b")
    m = mech.maps.frequency_map(d, "xy", 3, LOAD, PAYLOAD_KG, extent=1.0)
    centre = mech.solve_inverse(d, np.zeros(6), LOAD)
    at_home = float(modes.modes_at(d, centre, PAYLOAD_KG).frequencies_hz[0])
    assert m.first_frequency[1, 1] == pytest.approx(at_home, rel=1e-9)
    corner = mech.solve_inverse(d, [-1.0, -1.0, 0.0, 0.0, 0.0, 0.0], LOAD)
    f = float(modes.modes_at(d, corner, PAYLOAD_KG).frequencies_hz[0])
    assert m.first_frequency[0, 0] == pytest.approx(f, rel=1e-9)
    assert m.first_frequency[0, 0] < at_home                  # off home, lower (measured)
    from mechanism import plot
    fig = plot.plot_section_map(m, "first_frequency")
    assert "first natural frequency" in fig.axes[1].get_ylabel()
