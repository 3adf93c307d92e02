"""Values no other test checks, each against an independent reference: a bent hinge's stress
against E r kappa (pure bending, by hand), the stress-limited workspace against a grid of
compliant solves, the PRBM's Jacobian and stiffness in the rigid-link limit against the rigid
6-SPS (by hand from the paper's geometry), `design_margins` by hand from the paper's Table I, and
the committed optimised design re-scored against the figures the READMEs state."""

import dataclasses
import pathlib
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mechanism as mech
from mechanism import beam, frame, limb, prbm, workspace
from mechanism.core.units import DEG
from optimize import objectives, study


ROOT = pathlib.Path(__file__).resolve().parents[1]
TABLE1 = mech.reference.paper_tables()["table1"]   # the paper's Table I (mm, deg, MPa)
LOAD = mech.reference.paper_load()   # the paper's 27 N along -z (Section IV), N and N*mm


# ---------------------------------------------------------------- a bent hinge's stress

def _hinge_cantilever(design):
    """One hinge of `design`, its elements as the limb meshes them (`limb.limb_mesh`), as a
    cantilever along x clamped at its first node."""
    n = design.elements_per_hinge
    props = jax.tree_util.tree_map(lambda x: x[:n], jax.jit(limb.limb_mesh)(design).props)
    length = float(design.hinge_length)
    nodes = np.stack([np.linspace(0.0, length, n + 1), np.zeros(n + 1), np.zeros(n + 1)], 1)
    axes = jax.vmap(beam.element_axes)(jnp.asarray(nodes[:-1]), jnp.asarray(nodes[1:]))
    cantilever = frame.Frame(jnp.asarray(nodes), np.stack([np.arange(n), np.arange(1, n + 1)], 1),
                             axes, props)
    fixed = np.zeros((n + 1, 6), bool)
    fixed[0] = True
    return cantilever, fixed


def test_bent_hinge_stress_is_E_r_kappa():
    # Reference, by hand (Table I: r_f = 0.9 mm, l_f = 12 mm, E = 130 GPa; nu = 0.3): an end
    # moment M on a cantilever bends it at the constant curvature kappa = M / (E I) (the
    # internal moment is M at every section, at any rotation), so its tip turns by kappa l_f and
    # the outer fibre's stress is E r kappa = M r / I, I = pi r^4 / 4; no axial force, no torque.
    # A torque T twists it by T l_f / (G J) with tau = T r / J, J = pi r^4 / 2: von Mises
    # sqrt(3) tau. Through the limb's hinge elements and the stress recovery every solve uses
    # (`beam.peak_stress`, `frame.element_stresses`). Cases: a bend to the yield strength, a
    # bend through 90 degrees (kappa l_f = pi / 2: large rotations, the hand value still exact),
    # a torque to 500 MPa von Mises.
    d = mech.paper_design("b")
    cantilever, fixed = _hinge_cantilever(d)
    r, l_f, e = TABLE1["hinge_radius"], TABLE1["hinge_length"], TABLE1["E_hinge"]
    g = e / (2 * 1.3)
    inertia, polar = np.pi * r**4 / 4, np.pi * r**4 / 2
    n = d.elements_per_hinge + 1
    cases = [("bend to yield", 1, 862.0 * inertia / r),
             ("bend through 90 deg", 1, e * inertia * (np.pi / 2) / l_f),
             ("torque", 0, 500.0 / np.sqrt(3) * polar / r)]
    for name, axis, value in cases:
        moments = np.zeros((n, 3))
        moments[-1, axis] = value
        sol = mech.solve_frame(cantilever, fixed, np.zeros((n, 3)), moments)
        assert bool(sol.converged), name
        stress = np.asarray(frame.element_stresses(cantilever, sol.state))
        turn = np.asarray(mech.rotation.log_so3(sol.state.rotations[-1]))
        if axis == 1:
            kappa = turn[1] / l_f                      # the curvature the solve reached
            np.testing.assert_allclose(kappa, value / (e * inertia), rtol=1e-9, err_msg=name)
            np.testing.assert_allclose(stress, e * r * kappa, rtol=1e-9, err_msg=name)
            np.testing.assert_allclose(stress, value * r / inertia, rtol=1e-9, err_msg=name)
        else:
            np.testing.assert_allclose(turn[0], value * l_f / (g * polar), rtol=1e-9)
            np.testing.assert_allclose(stress, np.sqrt(3) * value * r / polar, rtol=1e-9)


@jax.jit
def _arc_stresses(design, kappa):
    """Every element's stress and the hinge stresses of limb 0 of `design` bent, at home, into a
    circular arc of curvature kappa (1/mm) in the plane of its x and z axes (each element keeps
    its length along the arc); the other limbs straight."""
    mesh = limb.limb_mesh(design)
    x, z = mesh.axes[0, :, 0], mesh.axes[0, :, 2]
    spin = -mesh.axes[0, :, 1]                         # turns x towards z
    s = mesh.fractions * design.limb_length            # arc length of every node, mm
    start = mesh.base_points[0]                        # the slider end at zero input
    points = (start[None, :] + (jnp.sin(kappa * s) / kappa)[:, None] * x[None, :]
              + ((1 - jnp.cos(kappa * s)) / kappa)[:, None] * z[None, :])
    turns = jax.vmap(lambda a: mech.rotation.exp_so3(a * spin))(kappa * s)
    rotation = turns[-1]                               # the platform turns with the limb's end
    centre = points[-1] - rotation @ mesh.platform_points[0]
    n = s.shape[0] - 2
    ends = mesh.platform_points + (jnp.array([0.0, 0.0, 1.0]) * mesh.home_height)[None, :]
    straight = mesh.base_points[:, None] + mesh.fractions[None, 1:-1, None] * (
        ends - mesh.base_points)[:, None]
    state = limb.LimbState(straight.at[0].set(points[1:-1]),
                           jnp.broadcast_to(jnp.eye(3), (6, n, 3, 3)).at[0].set(turns[1:-1]))
    _, natural = limb.element_forces(mesh, state, jnp.zeros(6), centre, rotation, jnp.zeros(6))
    return (limb.element_stresses(mesh, natural)[0],
            limb.hinge_stresses(mesh, natural, design.elements_per_hinge)[0])


def test_limb_hinge_stress_on_a_circular_arc_is_E_r_kappa():
    # Reference, by hand: a beam bent into a circular arc of curvature kappa, its length
    # unchanged along the arc, carries the moment E I kappa and no axial force, so every
    # element's outer fibre is at E r kappa: hinges E_h r_f kappa, strut E_s r_s kappa (Table I).
    # Through the limbs' own element forces and stress recovery (`limb.element_forces`,
    # `limb.hinge_stresses`: what `Equilibrium`'s stresses come from), on a state put there by
    # hand, not solved. Exact to O(theta^4), theta = kappa l an element's turn: the element's
    # local strain (chord less the bowing of a cubic) takes the arc's chord shortening,
    # l theta^2 / 24, exactly but leaves l theta^4 / 1920, an axial force and its share of the
    # moment; relative to E r kappa about theta^3 l / (1920 r): 6e-8 on a hinge element
    # (theta = 0.026), 3e-4 (and as much again in the moment) on the one 76 mm strut element
    # (theta = 0.32).
    for layout in "ab":
        d = mech.paper_design(layout)
        kappa = 500.0 / (TABLE1["E_hinge"] * TABLE1["hinge_radius"])   # hinges at 500 MPa
        elements, hinges = (np.asarray(a) for a in _arc_stresses(d, kappa))
        nh = d.elements_per_hinge
        hinge = TABLE1["E_hinge"] * TABLE1["hinge_radius"] * kappa
        np.testing.assert_allclose(elements[:nh], hinge, rtol=1e-6)
        np.testing.assert_allclose(elements[-nh:], hinge, rtol=1e-6)
        np.testing.assert_allclose(elements[nh:-nh],
                                   TABLE1["E_strut"] * TABLE1["strut_radius"] * kappa, rtol=2e-3)
        np.testing.assert_allclose(hinges, [500.0, 500.0], rtol=1e-6)


# ---------------------------------------------------------------- stress-limited workspace

# Four rays in the x-y plane (one Gauss point in cos(theta): theta = 90 deg; phi = 45, 135, 225,
# 315 deg: the quadrature's phi are offset by half a step, so no ray lies on +-x or +-y).
_RAYS = {"n_theta": 1, "n_phi": 4, "n_samples": 12, "n_refine": 3}


def _grid_crossing(design, direction, t_max, allowable):
    """Where the peak hinge stress of `mech.solve_inverse` under the paper's load crosses
    `allowable` along `direction` (mm from home), from two grids of 8 poses: [0, t_max], then
    the bracketing interval of the first, the crossing interpolated linearly in the second.
    Returns (crossing mm or t_max where no sample is above, the second grid's spacing mm)."""
    def peaks(ts):
        poses = np.concatenate([ts[:, None] * direction[None], np.zeros((len(ts), 3))], 1)
        eq = mech.solve_inverse(design, poses, LOAD)
        assert np.all(np.asarray(eq.converged))
        return np.max(np.asarray(eq.hinge_stress), axis=(1, 2))

    ts = np.linspace(0.0, t_max, 8)
    s = peaks(ts)
    above = np.flatnonzero(s > allowable)
    if len(above) == 0:
        return t_max, ts[1] - ts[0]
    k = above[0]
    ts = np.linspace(ts[k - 1], ts[k], 8)
    s = peaks(ts)
    k = np.flatnonzero(s > allowable)[0]
    w = (allowable - s[k - 1]) / (s[k] - s[k - 1])
    return ts[k - 1] + w * (ts[k] - ts[k - 1]), ts[1] - ts[0]


@pytest.mark.slow
def test_stress_limited_workspace_grows_with_the_allowable_and_ends_where_the_grid_crosses():
    # References: (1) the home stress, from `mech.solve_inverse` at the home pose under the load:
    # an allowable 1 % below it leaves nothing (volume 0, every radius 0), 1 % above it a
    # workspace; (2) a set that only grows with the allowable: volumes and every ray's radius
    # non-decreasing, up to the kinematic workspace (an infinite allowable); (3) along each ray,
    # the boundary where an independent grid of `solve_inverse` stresses crosses the allowable
    # (`_grid_crossing`), at 300 MPa and at the optimiser's 575 MPa: both crossings are linear
    # interpolations of the stress on a bracket, O(h^2) in its width h (the grid's: 0.1 mm), so
    # to 1 % of the grid's spacing, 1e-3 mm (measured: 4.4e-5 mm at most).
    b = mech.paper_design("b")
    home = mech.solve_inverse(b, np.zeros(6), LOAD)
    home_stress = float(np.max(np.asarray(home.hinge_stress)))
    allowables = [0.99 * home_stress, 1.01 * home_stress, 100.0, 300.0,
                  float(objectives.allowable_stress(b)), 862.0, np.inf]
    spaces = [workspace.stress_limited_workspace(b, LOAD, a, **_RAYS) for a in allowables]
    for a, ws in zip(allowables, spaces, strict=True):
        assert bool(ws.converged) and int(ws.result) == 0, a
        assert float(ws.home_stress) == pytest.approx(home_stress, rel=1e-9)  # solver tol.
    assert float(spaces[0].volume) == 0.0 and np.all(np.asarray(spaces[0].radii) == 0.0)
    assert float(spaces[1].volume) > 0.0 and np.all(np.asarray(spaces[1].radii) > 0.0)
    volumes = np.array([float(ws.volume) for ws in spaces])
    radii = np.array([np.asarray(ws.radii) for ws in spaces])
    assert np.all(np.diff(volumes[:5]) > 0) and np.all(np.diff(volumes) >= 0), volumes
    assert np.all(np.diff(radii, axis=0) >= 0), radii
    kinematic = np.asarray(spaces[-1].kinematic_radii)
    np.testing.assert_array_equal(radii[-1], kinematic)
    assert volumes[-1] == pytest.approx(float(spaces[-1].kinematic_volume), rel=1e-12)
    for index in (3, 4):                                          # 300 and 575 MPa
        ws = spaces[index]
        assert np.all(np.asarray(ws.stress_limited))
        for u, t_k, r in zip(np.asarray(ws.directions), kinematic, np.asarray(ws.radii),
                             strict=True):
            crossing, spacing = _grid_crossing(b, u, t_k, allowables[index])
            assert abs(r - crossing) < 0.01 * spacing, (allowables[index], u, r, crossing)


# ---------------------------------------------------------------- the PRBM's rigid limit

def _rigid_sps_jacobian():
    """d(strut lengths)/d(pose) (6, 6) of the rigid 6-SPS at home, by hand from Table I and the
    conventions of `mechanism.geometry`'s docstring (attachment angles t, platform offsets
    d = +-10 deg, straight limbs L = 2 l_f + l_s at home): rows [u_i, m_i x u_i] with u_i the
    unit limb vector and m_i the platform point from the platform centre; for a small motion
    (dc, omega) a limb lengthens by u . (dc + omega x m) (the joints sit on the limb's line, so
    their offsets along it do not enter)."""
    a = TABLE1["alpha_deg"]
    beta = 120.0 - a
    t = np.deg2rad([a / 2, a / 2 + beta, 180 - beta / 2, 180 + beta / 2, -(a / 2 + beta), -a / 2])
    offsets = np.deg2rad([10.0, -10.0, 10.0, -10.0, 10.0, -10.0])
    base = TABLE1["R"] * np.stack([-np.sin(t), np.cos(t), np.zeros(6)], 1)
    plat = TABLE1["r"] * np.stack([-np.sin(t + offsets), np.cos(t + offsets), np.zeros(6)], 1)
    length = 2 * TABLE1["hinge_length"] + TABLE1["strut_length"]
    z0 = np.sqrt(length**2 - np.sum((base - plat)[:, :2] ** 2, axis=1))
    np.testing.assert_allclose(z0, mech.reference.paper_tables()["home_height"], atol=5e-3)
    u = (plat + z0[:, None] * np.array([0.0, 0.0, 1.0]) - base) / length
    return np.concatenate([u, np.cross(plat, u)], axis=1)


_HINGE_RADII = (0.09, 0.009)   # mm: joint springs 1e4 and 1e8 times softer than Table I's


def _relative(a, b):
    return float(np.max(np.abs(a - b)) / np.max(np.abs(b)))


@pytest.mark.slow
def test_prbm_jacobian_tends_to_the_rigid_6sps_jacobian():
    # Reference: the rigid 6-SPS (spherical joints, rigid links of length l_s + l_f + e_i) by
    # hand (`_rigid_sps_jacobian`): d(pose)/d(e) = J^-1 at home (at zero rotation the Euler
    # angles' rates are the angular velocity). The PRBM tends to it where its joint springs
    # (K_b = E I / l_f, ~ r_f^4) vanish against the links' axial springs (~ r_f^2 through the
    # hinges in series): the hinge radius r_f -> 0, the error ~ r_f^2 (a factor 100 for r_f / 10).
    j_inv = np.linalg.inv(_rigid_sps_jacobian())
    jacobian = jax.jit(prbm.prbm_jacobian)
    for layout in "ab":                                # sliders held: their directions do not enter
        errors = []
        for r_f in _HINGE_RADII:
            d = dataclasses.replace(mech.paper_design(layout), hinge_radius=r_f)
            errors.append(_relative(np.asarray(jacobian(d, jnp.zeros(6))), j_inv))
        assert errors[-1] < 3e-5, (layout, errors)
        assert 80 < errors[0] / errors[1] < 120, (layout, errors)


def test_prbm_stiffness_is_symmetric_and_tends_to_the_rigid_6sps_stiffness():
    # References: reciprocity (Maxwell-Betti: a conservative structure's stiffness is
    # symmetric), at a loaded equilibrium away from home (the paper's fourth pose, 27 N and a
    # moment of 300 N mm about x and z: the bent joints carry moments); and
    # the rigid 6-SPS of axial springs by hand, K = J^T diag(k_a) J (J as in
    # `_rigid_sps_jacobian`, k_a the link's hinges and strut in series: its formula is checked by
    # hand in test_micro_stage.py), which the PRBM tends to as r_f -> 0 (error ~ r_f^2).
    d = mech.paper_design("a")
    inputs = np.asarray(mech.rigid_ik(d, mech.pose_from_degrees([0, 2, 0, 0, 0, 1]))[0])
    k = np.asarray(prbm.prbm_stiffness(d, inputs, load=LOAD + [0, 0, 0, 300.0, 0, 300.0]))
    assert _relative(k, k.T) < 1e-12 and not np.allclose(k[:3, 3:], 0.0)
    jac = _rigid_sps_jacobian()
    errors = []
    for r_f in _HINGE_RADII:
        soft = dataclasses.replace(d, hinge_radius=r_f)
        hand = jac.T @ (float(prbm.springs(soft).axial) * jac)
        errors.append(_relative(np.asarray(prbm.prbm_stiffness(soft, np.zeros(6))), hand))
    assert errors[-1] < 1e-6 and 80 < errors[0] / errors[1] < 120, errors


# ---------------------------------------------------------------- design margins

def test_design_margins_of_the_paper_designs_by_hand():
    # Reference: each rule of `design_margins` (its docstring) worked by hand from Table I
    # (r = 20, R = 90, alpha = 50 deg, r_f = 0.9, l_f = 12, r_s = 4, l_s = 76 mm, E_h = 130,
    # E_s = 70 GPa), the strokes +-5 mm and the rest as `paper_design` documents them (platform
    # offsets +-10 deg, no tilt, nu 0.30 / 0.33, yields 862 / 290 MPa, the catalogue PZT's 32 um,
    # a 10 mm platform).
    # The reach: every limb bridges the same horizontal gap, sqrt(R^2 + r^2 - 2 R r cos 10 deg)
    # (law of cosines), which the paper's home height also gives, sqrt(L^2 - z0^2).
    t = TABLE1
    length = 2 * t["hinge_length"] + t["strut_length"]
    gap = np.sqrt(t["R"] ** 2 + t["r"] ** 2 - 2 * t["R"] * t["r"] * np.cos(np.deg2rad(10.0)))
    z0 = mech.reference.paper_tables()["home_height"]
    assert gap == pytest.approx(np.sqrt(length**2 - z0**2), abs=0.01)  # z0 printed to 0.01 mm
    hand = {"platform_radius": 20.0, "base_radius": 90.0, "hinge_radius": 0.9,
            "hinge_length": 12.0, "strut_radius": 4.0, "strut_length": 76.0,
            "platform_thickness": 10.0, "hinge_thinner": 4.0 - 0.9, "alpha": np.deg2rad(50.0),
            "slider_tilts": np.full(6, np.pi / 2), "reach": length - gap, "strokes": 10.0,
            "extensions": 0.032, "hinge_youngs_modulus": 130000.0,
            "strut_youngs_modulus": 70000.0, "hinge_poisson_ratio": 0.5 - 0.30,
            "strut_poisson_ratio": 0.5 - 0.33, "hinge_yield_strength": 862.0,
            "strut_yield_strength": 290.0}
    for layout in "ab":
        margins = mech.design_margins(mech.paper_design(layout))
        assert set(margins) == set(hand)
        for rule, value in hand.items():
            np.testing.assert_allclose(np.asarray(margins[rule]), value, rtol=1e-12, atol=1e-12,
                                       err_msg=f"{layout}: {rule}")
    # a rule at its boundary: alpha = 120 deg - alpha (60 deg) is alpha's widest margin
    widest = dataclasses.replace(mech.paper_design("b"), alpha=60 * DEG)
    assert float(mech.design_margins(widest)["alpha"]) == pytest.approx(np.deg2rad(60.0))


# ---------------------------------------------------------------- the committed design

def _readme_figures():
    """The figures the READMEs print for the optimised design (`gradient_03`) and (b), with the
    number of decimals each is printed to: {key: (value, decimals)}."""
    def printed(text):
        return float(text), len(text.split(".")[1]) if "." in text else 0

    table = (ROOT / "experiments" / "README.md").read_text()
    row = re.search(r"\| largest workspace, correction <= \(b\) \(`gradient_03`\) \| "
                    r"([\d.]+) \(([\d.]+) x\) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|", table)
    b_row = re.search(r"\| \(b\) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \| ([\d.]+) \|", table)
    head = (ROOT / "README.md").read_text()
    line = re.search(r"at a max correction no larger than \(b\)'s \(([\d.]+) against ([\d.]+) "
                     r"um\), a ([\d.]+) x larger stress-limited workspace \(([\d.]+) against "
                     r"([\d.]+) mm\^3\)", head)
    assert row and b_row and line, "the READMEs' optimisation figures moved: update this test"
    keys = ["workspace_mm3", "ratio", "max_correction_um", "max_hinge_stress_MPa",
            "min_stiffness"]
    figures = {("table", k): printed(v) for k, v in zip(keys, row.groups(), strict=True)}
    figures[("table", "b_workspace_mm3")] = printed(b_row.group(1))
    for k, v in zip(["max_correction_um", "b_max_correction_um", "ratio", "workspace_mm3",
                     "b_workspace_mm3"], line.groups(), strict=True):
        figures[("headline", k)] = printed(v)
    return figures


@pytest.mark.slow
@pytest.mark.heavy
def test_committed_optimised_design_rescored_gives_the_readme_figures():
    # Reference: the figures README.md ("Headline results") and experiments/README.md
    # (optimize_layout, "Measured") print for the committed design (optimize.study) at the fine
    # estimator (`objectives.FINE`, `objectives.report`, as optimize_layout re-scores), each to
    # its printed precision (half a unit of its last digit). (b)'s printed workspace is the
    # ratio's denominator.
    figures = _readme_figures()
    design = study.committed_study().design
    row = objectives.report(design, objectives.reference_limits(), objectives.FINE)
    assert row["feasible"]
    ours = {"workspace_mm3": row["workspace_mm3"],
            "max_correction_um": 1e3 * row["max_correction_mm"],
            "max_hinge_stress_MPa": row["max_hinge_stress_MPa"],
            "min_stiffness": row["min_stiffness"]}
    for (where, key), (value, decimals) in figures.items():
        if key.startswith("b_"):
            continue
        if key == "ratio":
            # over the table's (b), 235.5: the headline's 236 is the same figure rounded
            mine = row["workspace_mm3"] / figures[("table", "b_workspace_mm3")][0]
        else:
            mine = ours[key]
        assert abs(mine - value) <= 0.5 * 10.0**-decimals * (1 + 1e-9), (where, key, mine, value)
