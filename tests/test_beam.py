import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mechanism import beam, linalg, rotation, section


E, NU = 130_000.0, 0.30
G = E / (2 * (1 + NU))
SEC = section.circular(0.9, NU)
LENGTH = 12.0


def _cantilever_tip(k, load):
    """Solve the 12x12 with node 1 clamped for a tip load (6,) at node 2."""
    return np.linalg.solve(np.asarray(k)[6:, 6:], load)


@pytest.mark.parametrize("shear", [False, True])
def test_linear_cantilever_closed_forms(shear):
    # Closed forms: tip deflection F L^3 / (3 E I) (+ F L / (kappa G A) with shear), tip rotation
    # under a tip moment M L / (E I), torsion T L / (G J), extension F L / (E A).
    k = beam.linear_stiffness(SEC, LENGTH, E, G, shear=shear)
    f = 1.0
    tip = _cantilever_tip(k, np.array([0, f, 0, 0, 0, 0]))
    expected = f * LENGTH**3 / (3 * E * SEC.inertia_z)
    if shear:
        expected += f * LENGTH / (SEC.shear_factor_y * G * SEC.area)
    assert tip[1] == pytest.approx(float(expected), rel=1e-12)
    tip = _cantilever_tip(k, np.array([0, 0, 0, 0, 1.0, 0]))
    assert tip[4] == pytest.approx(float(LENGTH / (E * SEC.inertia_y)), rel=1e-12)
    tip = _cantilever_tip(k, np.array([0, 0, 0, 1.0, 0, 0]))
    assert tip[3] == pytest.approx(float(LENGTH / (G * SEC.torsion)), rel=1e-12)
    tip = _cantilever_tip(k, np.array([1.0, 0, 0, 0, 0, 0]))
    assert tip[0] == pytest.approx(float(LENGTH / (E * SEC.area)), rel=1e-12)


# A rectangle 1.2 (along z) x 2 (along y) mm, 3 mm long: shear-flexible (Phi_z = 1.39, Phi_y =
# 0.52); its two shear factors unequal on purpose, so that a plane given the other's is caught.
RECT = section.Section(*(jnp.asarray(v, jnp.float64) for v in
                         (2.4, 2.0 * 1.2**3 / 12, 1.2 * 2.0**3 / 12, 0.2, 5 / 6, 0.8, 1.0)))
SHORT = 3.0
# (lateral dof, rotation dofs at node 1 and 2, inertia, shear factor) per bending plane.
PLANES = (((1, 5, 11), RECT.inertia_z, RECT.shear_factor_y),   # x-y: bending about z
          ((2, 4, 10), RECT.inertia_y, RECT.shear_factor_z))   # x-z: bending about y


def _timoshenko_by_flexibility(sec, l):
    """The 12x12 from beam theory alone, without Phi: a cantilever's tip flexibility under a tip
    force P and moment M (deflection P l^3 / 3EI + P l / (kappa G A) + M l^2 / 2EI, rotation
    P l^2 / 2EI + M l / EI: shear adds deflection, never rotation), inverted, and spread over both
    nodes by rigid-body kinematics (the tip's deformation relative to node 1's rigid motion,
    d = D u: K = D^T F^-1 D). Axial E A / l, torsion G J / l."""
    area, iy, iz, j, ky, kz = (float(v) for v in sec[:6])
    k = np.zeros((12, 12))
    # sign: a rotation about +z turns the x axis towards +y, one about +y towards -z.
    for dofs, inertia, kappa, sign in (((1, 5, 7, 11), iz, ky, 1.0), ((2, 4, 8, 10), iy, kz, -1.0)):
        ei = E * inertia
        flex = np.array([[l**3 / (3 * ei) + l / (kappa * G * area), sign * l**2 / (2 * ei)],
                         [sign * l**2 / (2 * ei), l / ei]])
        d = np.array([[-1.0, -sign * l, 1.0, 0.0], [0.0, -1.0, 0.0, 1.0]])
        k[np.ix_(dofs, dofs)] = d.T @ np.linalg.inv(flex) @ d
    for a, b, stiff in ((0, 6, E * area / l), (3, 9, G * j / l)):
        k[np.ix_([a, b], [a, b])] = stiff * np.array([[1.0, -1.0], [-1.0, 1.0]])
    return k


def test_timoshenko_shear_term_against_closed_forms():
    # Reference 1: the whole 12x12 built from cantilever flexibilities (beam theory, no Phi).
    # Reference 2: Przemieniecki's entries ("Theory of Matrix Structural Analysis", 1968, sec.
    # 5.6) with Phi = 12 E I / (kappa G A l^2): k22 = 12 E I / (l^3 (1 + Phi)),
    # k66 = (4 + Phi) E I / (l (1 + Phi)), k6,12 = (2 - Phi) E I / (l (1 + Phi)); Phi = 0 without
    # shear. Reference 3, direction and size: a tip force P deflects a cantilever by
    # P l^3 / 3EI + P l / (kappa G A) = (P l^3 / 3EI) (1 + Phi / 4) (one element is exact for it):
    # shear makes it softer (Phi > 0) by exactly the factor 1 + Phi / 4, and leaves the tip
    # rotation under that force, and the whole response to a tip moment, unchanged.
    k = np.asarray(beam.linear_stiffness(RECT, SHORT, E, G, shear=True))
    k_eb = np.asarray(beam.linear_stiffness(RECT, SHORT, E, G, shear=False))
    np.testing.assert_allclose(k, _timoshenko_by_flexibility(RECT, SHORT), rtol=0,
                               atol=1e-12 * np.abs(k).max())
    l = SHORT
    for (lateral, rot1, rot2), inertia, kappa in PLANES:
        ei = E * float(inertia)
        phi = 12 * ei / (float(kappa) * G * float(RECT.area) * l**2)
        assert phi > 0.5                                      # shear matters on this beam
        for matrix, p in ((k, phi), (k_eb, 0.0)):
            assert matrix[lateral, lateral] == pytest.approx(12 * ei / (l**3 * (1 + p)), rel=1e-12)
            assert matrix[rot1, rot1] == pytest.approx((4 + p) * ei / (l * (1 + p)), rel=1e-12)
            assert matrix[rot1, rot2] == pytest.approx((2 - p) * ei / (l * (1 + p)), rel=1e-12)
        force = np.zeros(6)
        force[lateral] = 1.0
        tip, tip_eb = _cantilever_tip(k, force), _cantilever_tip(k_eb, force)
        assert tip[lateral] == pytest.approx(l**3 / (3 * ei) * (1 + phi / 4), rel=1e-12)
        assert tip[lateral] / tip_eb[lateral] == pytest.approx(1 + phi / 4, rel=1e-12)
        assert tip[lateral] > tip_eb[lateral]                 # direction: softer
        assert abs(tip[rot2 - 6]) == pytest.approx(l**2 / (2 * ei), rel=1e-12)
        assert tip[rot2 - 6] == pytest.approx(tip_eb[rot2 - 6], rel=1e-12)
        moment = np.zeros(6)
        moment[rot2 - 6] = 1.0
        np.testing.assert_allclose(_cantilever_tip(k, moment), _cantilever_tip(k_eb, moment),
                                   rtol=1e-12, atol=1e-12 * l**2 / ei)


def test_linear_stiffness_symmetric_with_six_rigid_modes():
    k = np.asarray(beam.linear_stiffness(SEC, LENGTH, E, G))
    np.testing.assert_allclose(k, k.T, rtol=0, atol=1e-9 * np.abs(k).max())
    eig = np.linalg.eigvalsh(k)
    assert np.sum(np.abs(eig) < 1e-9 * eig.max()) == 6 and eig.min() > -1e-9 * eig.max()


def _nodes(frame, x1, length=LENGTH, lever2=np.zeros(3)):
    x2 = x1 + length * frame[:, 0]
    return (x1, jnp.zeros(3), frame), (x2 - lever2, lever2, frame)


def test_tangent_at_straight_unloaded_state_is_the_linear_matrix():
    props = beam.element_properties(SEC, LENGTH, E, G)
    frame = rotation.exp_so3(jnp.array([0.3, -0.7, 1.1]))
    n1, n2 = _nodes(frame, jnp.array([1.0, 2.0, 3.0]))
    g, h = beam.exact_tangent(n1, n2, props)
    k = beam.to_global(beam.linear_stiffness(SEC, LENGTH, E, G), frame)
    assert float(jnp.max(jnp.abs(g))) < 1e-9
    np.testing.assert_allclose(h, k, rtol=0, atol=1e-13 * float(jnp.abs(k).max()))
    # The cheap corotated tangent agrees there too, with a node carried on a lever arm.
    lever = jnp.array([3.0, -1.0, 2.0])
    n1, n2 = _nodes(frame, jnp.array([1.0, 2.0, 3.0]), lever2=lever)
    _, h_exact = beam.exact_tangent(n1, n2, props)
    h_cheap = beam.closed_form_tangent(beam.element_kinematics(n1, n2, props), props)
    np.testing.assert_allclose(h_cheap, h_exact, rtol=0, atol=1e-12 * float(jnp.abs(h_exact).max()))


def _deformed(seed, scale, lever=np.zeros(3)):
    rng = np.random.default_rng(seed)
    frame = rotation.exp_so3(jnp.asarray(rng.normal(size=3)))
    t1 = rotation.exp_so3(jnp.asarray(scale * rng.normal(size=3))) @ frame
    t2 = rotation.exp_so3(jnp.asarray(scale * rng.normal(size=3))) @ frame
    x1 = jnp.asarray(rng.normal(size=3))
    x2 = x1 + LENGTH * (1 + 1e-4) * frame[:, 0] + 0.3 * scale * jnp.asarray(rng.normal(size=3))
    return (x1, jnp.zeros(3), t1), (x2 - lever, jnp.asarray(lever), t2)


def test_natural_jacobian_gives_the_autodiff_forces():
    # f = B^T dU/dd with the closed-form derivative B of the natural deformations.
    props = beam.element_properties(SEC, LENGTH, E, G)
    (x1, _, t1), (x2, _, t2) = _deformed(3, 0.1)
    frame = beam.corotated_frame(x1, t1, x2, t2)
    d = beam.natural_deformation(x1, t1, x2, t2, LENGTH)
    b, _ = beam.natural_jacobian(x1, t1, x2, t2, frame, d)
    f = b.T @ jax.grad(beam.natural_energy)(d, props)
    g = beam.exact_forces((x1, jnp.zeros(3), t1), (x2, jnp.zeros(3), t2), props)
    np.testing.assert_allclose(f, g, rtol=0, atol=1e-12 * float(jnp.abs(g).max()))


def test_closed_form_forces_equal_the_autodiff_gradient():
    # beam.closed_form_forces (B^T dU/dd, carried onto a lever) against the autodiff gradient of
    # the strain energy, on large deformations and with a rigid-body lever at node 2.
    for bowing in (True, False):
        props = beam.element_properties(SEC, LENGTH, E, G, beam.BeamModel(bowing=bowing))
        for seed, scale in ((4, 0.05), (5, 0.3)):
            n1, n2 = _deformed(seed, scale, lever=np.array([3.0, -1.0, 2.0]))
            f, natural = beam.closed_form_forces(beam.element_kinematics(n1, n2, props), props)
            g = beam.exact_forces(n1, n2, props)
            np.testing.assert_allclose(f, g, rtol=0, atol=1e-12 * float(jnp.abs(g).max()))
            x1, x2 = n1[0] + n1[1], n2[0] + n2[1]
            d = beam.natural_deformation(x1, n1[2], x2, n2[2], LENGTH)
            np.testing.assert_allclose(natural, jax.grad(beam.natural_energy)(d, props),
                                       rtol=1e-13, atol=0)


def test_corotated_stiffness_approaches_the_exact_tangent():
    # Against the autodiff Hessian: what is left out is second order in the local rotations
    # (times the moments), so the error falls quadratically with them.
    props = beam.element_properties(SEC, LENGTH, E, G)
    errors = []
    for scale in (0.01, 0.02, 0.04):
        n1, n2 = _deformed(1, scale, lever=np.array([3.0, -1.0, 2.0]))
        _, exact = beam.exact_tangent(n1, n2, props)
        k = beam.closed_form_tangent(beam.element_kinematics(n1, n2, props), props)
        np.testing.assert_allclose(k, k.T, rtol=0, atol=1e-12 * float(jnp.abs(k).max()))
        errors.append(float(jnp.abs(k - exact).max() / jnp.abs(exact).max()))
    assert errors[-1] < 1e-4, errors
    assert errors[1] / errors[0] > 3.0 and errors[2] / errors[1] > 3.0, errors  # ~4: quadratic


def test_left_jacobian_inverse():
    # exp(phi + J_l^-1 dpsi) = exp(dpsi) exp(phi) to first order in dpsi, at a finite angle and at 0.
    for phi in (jnp.array([0.4, -0.9, 0.3]), jnp.zeros(3)):
        dpsi = 1e-6 * jnp.array([1.0, 2.0, -1.5])
        lhs = rotation.exp_so3(phi + rotation.left_jacobian_inverse(phi) @ dpsi)
        rhs = rotation.exp_so3(dpsi) @ rotation.exp_so3(phi)
        np.testing.assert_allclose(lhs, rhs, rtol=0, atol=1e-11)


def test_natural_map_carries_the_linear_stiffness():
    # The local 12x12 is B^T K_nat B: the natural deformations span everything but the six
    # rigid modes, which B maps to zero.
    props = beam.element_properties(SEC, LENGTH, E, G)
    b = beam.natural_map(LENGTH)
    np.testing.assert_allclose(b.T @ props.natural_stiffness @ b, props.local_stiffness, rtol=0,
                               atol=1e-12 * float(jnp.abs(props.local_stiffness).max()))


@pytest.mark.parametrize("bowing", [True, False])
def test_bowing_makes_an_inextensible_arc_stress_free_axially(bowing):
    # Nodes on a circular arc of length L (curvature kappa) with tangent triads: the centreline
    # keeps its length, so the exact axial force is zero. The bowing term sees the arc length to
    # O((kappa L)^4); the plain chord strain charges the chord shortening L (kappa L)^2 / 24 as
    # compression (Pacoste & Eriksson 1997; chord 2 sin(kappa L / 2) / kappa of an arc).
    props = beam.element_properties(SEC, LENGTH, E, G, beam.BeamModel(bowing=bowing))
    kappa = 0.02
    chord = 2 * np.sin(kappa * LENGTH / 2) / kappa
    t1 = rotation.exp_so3(jnp.array([0.0, 0.0, -kappa * LENGTH / 2]))
    t2 = rotation.exp_so3(jnp.array([0.0, 0.0, kappa * LENGTH / 2]))
    g = beam.exact_forces((jnp.zeros(3), jnp.zeros(3), t1),
                             (jnp.array([chord, 0.0, 0.0]), jnp.zeros(3), t2), props)
    axial, moment = float(g[6]), float(g[11])
    ea, ei = float(E * SEC.area), float(E * SEC.inertia_z)
    assert moment == pytest.approx(ei * kappa, rel=1e-3)
    shortening = LENGTH * (kappa * LENGTH) ** 2 / 24
    if bowing:
        assert abs(axial) < 1e-2 * ea * shortening / LENGTH
    else:
        assert axial == pytest.approx(-ea * shortening / LENGTH, rel=1e-2)


def test_objectivity():
    props = beam.element_properties(SEC, LENGTH, E, G)
    frame = rotation.exp_so3(jnp.array([0.2, 0.1, -0.4]))
    x1, x2 = jnp.array([0.0, 0.0, 0.0]), LENGTH * frame[:, 0]
    # A rigid motion of the straight element stores no energy.
    q = rotation.exp_so3(jnp.array([1.0, 2.0, -0.5]))
    shift = jnp.array([5.0, -3.0, 2.0])
    assert float(beam.strain_energy(q @ x1 + shift, q @ frame, q @ x2 + shift, q @ frame,
                                    props)) < 1e-18
    # A deformed state, rigidly rotated, keeps its energy and its forces turn with it.
    t1 = rotation.exp_so3(jnp.array([0.05, -0.02, 0.03])) @ frame
    t2 = rotation.exp_so3(jnp.array([-0.04, 0.06, 0.01])) @ frame
    x2d = x2 + jnp.array([0.1, -0.2, 0.05])
    e0 = beam.strain_energy(x1, t1, x2d, t2, props)
    e1 = beam.strain_energy(q @ x1 + shift, q @ t1, q @ x2d + shift, q @ t2, props)
    assert float(e0) > 1.0 and float(e1) == pytest.approx(float(e0), rel=1e-12)
    g0 = beam.exact_forces((x1, jnp.zeros(3), t1), (x2d, jnp.zeros(3), t2), props)
    g1 = beam.exact_forces((q @ x1 + shift, jnp.zeros(3), q @ t1),
                              (q @ x2d + shift, jnp.zeros(3), q @ t2), props)
    np.testing.assert_allclose(g1, jnp.kron(jnp.eye(4), q) @ g0, atol=1e-9 * float(jnp.abs(g0).max()))
    # Internal forces of a free element balance: sum of forces and of moments about the origin.
    f1, m1, f2, m2 = g0[:3], g0[3:6], g0[6:9], g0[9:]
    np.testing.assert_allclose(f1 + f2, 0, atol=1e-9 * float(jnp.abs(g0).max()))
    np.testing.assert_allclose(jnp.cross(x1, f1) + jnp.cross(x2d, f2) + m1 + m2, 0,
                               atol=1e-8 * float(jnp.abs(g0).max()))


def test_rotation_maps_are_smooth_at_zero():
    phi = jnp.array([1e-9, -2e-9, 3e-9])
    np.testing.assert_allclose(rotation.log_so3(rotation.exp_so3(phi)), phi, rtol=1e-12)
    big = jnp.array([1.0, -2.0, 0.5])
    np.testing.assert_allclose(rotation.log_so3(rotation.exp_so3(big)), big, rtol=1e-12)
    jac = jax.jacfwd(lambda p: rotation.log_so3(rotation.exp_so3(p)))(jnp.zeros(3))
    np.testing.assert_allclose(jac, np.eye(3), atol=1e-15)
    hess = jax.hessian(lambda p: jnp.trace(rotation.exp_so3(p)))(jnp.zeros(3))
    np.testing.assert_allclose(hess, -2 * np.eye(3), atol=1e-14)  # tr exp = 1 + 2 cos|phi|


def test_peak_stress_closed_forms():
    # Pure bending: sigma = M r / I; pure torsion: von Mises sqrt(3) T r / J.
    props = beam.element_properties(SEC, LENGTH, E, G)
    frame = jnp.eye(3)
    kappa = 1e-3  # uniform curvature about z (rad/mm): end rotations -+ kappa L / 2 about z
    # An arc of length L has the chord L (1 - (kappa L)^2 / 24) to this order, the bowing term's.
    x1, x2 = jnp.zeros(3), jnp.array([LENGTH * (1 - (kappa * LENGTH) ** 2 / 24), 0.0, 0.0])
    t1 = rotation.exp_so3(jnp.array([0.0, 0.0, -kappa * LENGTH / 2])) @ frame
    t2 = rotation.exp_so3(jnp.array([0.0, 0.0, kappa * LENGTH / 2])) @ frame
    sigma = beam.peak_stress(x1, t1, x2, t2, props)
    assert float(sigma) == pytest.approx(E * kappa * 0.9, rel=1e-6)
    twist = 1e-3  # rad over the element
    t2 = rotation.exp_so3(jnp.array([twist, 0.0, 0.0])) @ frame
    vm = beam.peak_stress(x1, frame, jnp.array([LENGTH, 0.0, 0.0]), t2, props)
    assert float(vm) == pytest.approx(np.sqrt(3) * G * twist / LENGTH * 0.9, rel=1e-6)


def test_small_solvers_match_numpy():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    a = a @ a.T + 6 * np.eye(6)
    b = rng.normal(size=(6, 3))
    np.testing.assert_allclose(linalg.spd_solve(jnp.asarray(a), jnp.asarray(b)),
                               np.linalg.solve(a, b), rtol=1e-12)
    m = 20
    full = rng.normal(size=(6 * m, 6 * m)) * 0.1
    full = full @ full.T
    mask = np.abs(np.subtract.outer(np.arange(6 * m) // 6, np.arange(6 * m) // 6)) <= 1
    full = full * mask + 10 * np.eye(6 * m)
    diag = np.stack([full[6 * i:6 * i + 6, 6 * i:6 * i + 6] for i in range(m)])
    upper = np.stack([full[6 * i:6 * i + 6, 6 * i + 6:6 * i + 12] for i in range(m - 1)])
    rhs = rng.normal(size=(6 * m, 2))
    # Eliminate all but the last node, solve that one, back-substitute: the full solution.
    s_last, s_inv, c = linalg.chain_factor(jnp.asarray(diag), jnp.asarray(upper))
    b_last, z = linalg.chain_reduce(s_inv, c, jnp.asarray(rhs.reshape(m, 6, 2)))
    x_last = np.linalg.solve(s_last, b_last)
    x = linalg.chain_back(c, z, jnp.asarray(x_last))
    np.testing.assert_allclose(np.concatenate([np.asarray(x), x_last[None]]).reshape(-1, 2),
                               np.linalg.solve(full, rhs), rtol=1e-10)


def test_spd_solve_is_accurate_on_badly_scaled_systems():
    # Stiffness blocks mix N/mm and N*mm/rad: a = D s D, s a well-conditioned SPD matrix, D spread
    # over six decades; the exact x is set and b = a x formed, so the reference is x itself. The
    # error, in the scaled unknowns D x, stays at round-off (unscaled elimination: 2e-9).
    rng = np.random.default_rng(3)
    worst = {"scaled": 0.0, "unscaled": 0.0}
    for _ in range(50):
        m = rng.normal(size=(6, 6))
        d = 10.0 ** rng.uniform(-3, 3, 6)
        a = d[:, None] * (m @ m.T + 6 * np.eye(6)) * d[None, :]
        x = rng.normal(size=(6, 2)) / d[:, None]
        for name, solve in (("scaled", linalg.spd_solve), ("unscaled", linalg.gauss_jordan)):
            y = np.asarray(solve(jnp.asarray(a), jnp.asarray(a @ x)))
            error = np.max(np.abs((y - x) * d[:, None])) / np.max(np.abs(x * d[:, None]))
            worst[name] = max(worst[name], error)
    assert worst["scaled"] < 1e-13 < 1e-11 < worst["unscaled"], worst


def test_pivoted_small_solve_matches_numpy():
    # General (non-symmetric) systems, one with a zero leading pivot that needs a row swap;
    # reference: numpy's LAPACK solve.
    rng = np.random.default_rng(1)
    for n in (1, 3, 6):
        for trial in range(5):
            a = rng.normal(size=(n, n))
            if trial == 0 and n > 1:
                a[0, 0] = 0.0
            b = rng.normal(size=(n, 2))
            np.testing.assert_allclose(linalg.small_solve(jnp.asarray(a), jnp.asarray(b)),
                                       np.linalg.solve(a, b), rtol=1e-10, atol=1e-12)
            np.testing.assert_allclose(linalg.small_solve(jnp.asarray(a), jnp.asarray(b[:, 0])),
                                       np.linalg.solve(a, b[:, 0]), rtol=1e-10, atol=1e-12)
