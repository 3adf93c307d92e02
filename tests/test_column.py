"""A single limb of (b) as a column, hinge - strut - hinge, clamped at both ends as the limb is:
the buckling load of our beams (the straight, compressed limb's tangent losing positive
definiteness) against the closed form of the stepped column, worked from the beam equations.

The closed form (the method of Timoshenko and Gere, Theory of Elastic Stability, 2nd ed. 1961,
Sec. 2.10, bars with changes in cross section): in each segment k of bending stiffness EI_k under
the axial load P, EI w'''' + P w'' = 0, so w = A + B s + C cos(k s) + D sin(k s), k^2 = P / EI_k;
the shear EI w''' + P w' reduces to P B. At each change of section w, w', the moment EI w'' and
the shear are continuous; at the base w = w' = 0; at the top w = w' = 0 (no sway: the platform
end held) or w' = 0 and zero shear (sway: the platform end guided, free to move sideways). The
buckling load is the least P at which the 12 x 12 determinant of these conditions vanishes.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.optimize import brentq

import mechanism as mech
from mechanism.beams import frame as frame_mod
from mechanism.beams.section import circular


def closed_form(segments, sway, near=None):
    """Least buckling load (N) of a column of segments [(EI N*mm^2, length mm)]; `near`: a load
    known to lie within 10 % of it (the search then stays there)."""
    def matrix(p):
        m = np.zeros((12, 12))
        rows = []

        def terms(k, ei, s, what):
            c, sn = np.cos(k * s), np.sin(k * s)
            return {"w": [1, s, c, sn], "dw": [0, 1, -k * sn, k * c],
                    "moment": [0, 0, -ei * k**2 * c, -ei * k**2 * sn],
                    "shear": [0, p, 0, 0]}[what]

        ks = [np.sqrt(p / ei) for ei, _ in segments]
        for what in ("w", "dw"):                                  # the base
            r = np.zeros(12)
            r[0:4] = terms(ks[0], segments[0][0], 0.0, what)
            rows.append(r)
        for j in range(2):                                        # the changes of section
            ei, length = segments[j]
            for what in ("w", "dw", "moment", "shear"):
                r = np.zeros(12)
                r[4 * j:4 * j + 4] = terms(ks[j], ei, length, what)
                r[4 * j + 4:4 * j + 8] = -np.asarray(terms(ks[j + 1], segments[j + 1][0], 0.0,
                                                           what))
                rows.append(r)
        ei, length = segments[2]
        for what in (("dw", "shear") if sway else ("w", "dw")):   # the top
            r = np.zeros(12)
            r[8:12] = terms(ks[2], ei, length, what)
            rows.append(r)
        m[:] = rows
        return m

    def det(p):
        m = matrix(p)
        return np.linalg.det(m / np.abs(m).max(axis=1, keepdims=True))

    grid = np.geomspace(1.0, 1e6, 2000) if near is None else np.geomspace(0.9 * near,
                                                                           1.1 * near, 50)
    values = np.array([det(p) for p in grid])
    k = int(np.flatnonzero(np.sign(values[1:]) != np.sign(values[:-1]))[0])
    return brentq(det, grid[k], grid[k + 1], xtol=1e-12, rtol=1e-13)


def limb_column(design, per_hinge, per_strut, model=mech.PLAIN_COROTATIONAL):
    """The limb as a straight frame along x."""
    lf, ls = float(design.hinge_length), float(design.strut_length)
    xs = np.concatenate([np.linspace(0, lf, per_hinge + 1),
                         lf + np.linspace(0, ls, per_strut + 1)[1:],
                         lf + ls + np.linspace(0, lf, per_hinge + 1)[1:]])
    nodes = np.stack([xs, np.zeros_like(xs), np.zeros_like(xs)], axis=1)
    conn = np.stack([np.arange(len(xs) - 1), np.arange(1, len(xs))], axis=1)

    def frame_of(radius, material):
        m = material
        return frame_mod.make_frame(nodes, conn, circular(float(radius), float(m.poisson_ratio)),
                                    float(m.youngs_modulus), float(m.shear_modulus), model)

    hinge = frame_of(design.hinge_radius, design.hinge_material)
    strut = frame_of(design.strut_radius, design.strut_material)
    is_strut = np.zeros(len(conn), bool)
    is_strut[per_hinge:per_hinge + per_strut] = True
    props = type(hinge.props)(*(np.where(is_strut.reshape((-1,) + (1,) * (np.ndim(h) - 1)), s, h)
                                for h, s in zip(hinge.props, strut.props, strict=True)))
    return hinge._replace(props=props)


def eigenvalue_of_load(frame, sway):
    """P (N) -> the least eigenvalue of the tangent (free dofs) of the straight limb under P,
    compiled once: the straight state is the equilibrium, each element shortened by P l / EA
    (exact for these elements' axial force EA / l times the stretch)."""
    n = frame.nodes.shape[0]
    fixed = np.zeros((n, 6), bool)
    fixed[0] = True
    fixed[-1] = [False, not sway, not sway, True, True, True]
    free = np.flatnonzero(~fixed.reshape(-1))
    lengths, area_e = frame.props.length, frame.props.local_stiffness[:, 0, 0]

    @jax.jit
    def lowest(p):
        steps = lengths * (1 - p / (area_e * lengths))
        x = jnp.concatenate([jnp.zeros(1), jnp.cumsum(steps)])
        state = frame_mod.FrameState(jnp.stack([x, 0 * x, 0 * x], axis=1),
                                     jnp.broadcast_to(jnp.eye(3), (n, 3, 3)))
        k = frame_mod.assemble_tangent(frame, state)
        return jnp.linalg.eigvalsh(k[jnp.ix_(free, free)])[0]

    return lambda p: float(lowest(p))


def buckling_load(frame, sway, guess):
    """The load where that eigenvalue changes sign, bracketed around `guess` (N)."""
    return brentq(eigenvalue_of_load(frame, sway), 0.5 * guess, 1.5 * guess, xtol=1e-6 * guess)


@pytest.mark.slow
@pytest.mark.parametrize("sway", [False, True])
def test_the_limb_buckles_where_the_stepped_column_does(sway):
    """(b)'s limb, Euler-Bernoulli beams (`PLAIN_COROTATIONAL`, the closed form's theory), 8
    elements a hinge and 8 in the strut: our tangent loses positive definiteness within 0.5 % of
    the closed form on the lengths the load has shortened (measured -0.14 % without sway, -0.01 %
    with), nearer to it than to the inextensible one (2.7 % lower without sway: the hinges are
    at 1.8 GPa, 1.4 % strain, there); the residual is of the order of that strain, which the
    element carries on its reference length in bending. Coarser meshes buckle later (2 and 2:
    +18 % without sway); the toolkit's default (2 a hinge, 1 in the strut) is printed: +19 %
    without sway (far above yield: never the limit), +0.6 % with."""
    b = mech.paper_design("b")
    ei_h = float(b.hinge_material.youngs_modulus) * np.pi * float(b.hinge_radius) ** 4 / 4
    ei_s = float(b.strut_material.youngs_modulus) * np.pi * float(b.strut_radius) ** 4 / 4
    lf, ls = float(b.hinge_length), float(b.strut_length)
    ea_h = float(b.hinge_material.youngs_modulus) * np.pi * float(b.hinge_radius) ** 2
    ea_s = float(b.strut_material.youngs_modulus) * np.pi * float(b.strut_radius) ** 2
    area_h = np.pi * float(b.hinge_radius) ** 2
    inextensible = closed_form([(ei_h, lf), (ei_s, ls), (ei_h, lf)], sway)
    exact = inextensible
    for _ in range(8):     # the segments shortened by the load before they buckle: l (1 - P / EA)
        exact = closed_form([(ei_h, lf * (1 - exact / ea_h)), (ei_s, ls * (1 - exact / ea_s)),
                             (ei_h, lf * (1 - exact / ea_h))], sway, near=exact)
    fine = buckling_load(limb_column(b, 8, 8), sway, exact)
    coarse = buckling_load(limb_column(b, 2, 2), sway, exact)
    default = buckling_load(limb_column(b, b.elements_per_hinge, b.elements_per_strut), sway,
                            exact)
    print(f"sway={sway}: closed form {inextensible:.2f} N inextensible, {exact:.2f} N on the "
          f"shortened lengths; hinge stress there {exact / area_h:.0f} MPa; ours 8/8: {fine:.2f}, "
          f"2/2: {coarse:.2f}, default: {default:.2f}")
    assert fine == pytest.approx(exact, rel=5e-3)
    assert abs(fine - exact) < abs(fine - inextensible)
    assert abs(fine / exact - 1) < abs(coarse / exact - 1)
    assert abs(default / exact - 1) > abs(fine / exact - 1)


def test_the_closed_form_is_eulers_for_a_uniform_column():
    """One section throughout: 4 pi^2 EI / L^2 clamped-clamped, pi^2 EI / L^2 with sway
    (guided end) (Timoshenko and Gere, Sec. 2.2, 2.3)."""
    ei, length = 1e5, 30.0
    segments = [(ei, length / 3)] * 3
    assert closed_form(segments, False) == pytest.approx(4 * np.pi**2 * ei / length**2, rel=1e-9)
    assert closed_form(segments, True) == pytest.approx(np.pi**2 * ei / length**2, rel=1e-9)

