"""Physics invariants of the compliant solves, each against the law, not against the code:
three-fold symmetry, invariance under a turn of the whole problem, reciprocity (a symmetric
stiffness, the inverse of the compliance measured by finite differences, and OpenSees' own),
energy balance, and the small-load limit (odd in the load, the linear model)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import need_fe_code

import mechanism as mech
from mechanism import equilibrium, fe, limb as limb_mod, rotation


LOAD = np.array([6.0, -4.0, -27.0, 0.0, 0.0, 150.0])  # a sideways force and a moment about z
POSE = np.array([0.8, -0.5, 0.3, *np.deg2rad([0.5, -0.3, 0.7])])


def _rz(angle):
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _turned(pose, load, angle):
    """A pose and wrench turned about the base z axis by `angle` (rad)."""
    r = _rz(angle)
    rot = r @ np.asarray(rotation.euler_to_matrix(jnp.asarray(pose[3:]))) @ r.T
    euler = np.asarray(rotation.matrix_to_euler(jnp.asarray(rot)))
    return (np.concatenate([r @ pose[:3], euler]),
            np.concatenate([r @ load[:3], r @ load[3:]]))


def _spatial(eq_a, eq_b):
    """Displacement of eq_b from eq_a: centre (mm) and spatial rotation vector (rad)."""
    turn = np.asarray(rotation.log_so3(jnp.asarray(np.asarray(eq_b.rotation)
                                                   @ np.asarray(eq_a.rotation).T)))
    return np.concatenate([np.asarray(eq_b.centre) - np.asarray(eq_a.centre), turn])


def _pick(eq, i):
    return jax.tree_util.tree_map(lambda a: a[i], eq)


@pytest.mark.parametrize("layout", ["a", "b"])
def test_three_fold_symmetry(layout):
    # The paper's designs are three-fold symmetric about z: a turn of +120 deg takes limb i's
    # attachment, slider direction and platform point onto limb i + 2's (mechanism/geometry.py's
    # angles). A pose and wrench turned by 120 and 240 deg must then give the same inputs,
    # corrections, stresses and actuator forces, moved two limbs on per turn. Nothing in the limb
    # frames or meshes imposes this; the limbs are meshed one by one in their own frames.
    d = mech.paper_design(layout)
    cases = [_turned(POSE, LOAD, k * 2 * np.pi / 3) for k in range(3)]
    inv = mech.solve_inverse(d, np.stack([c[0] for c in cases]),
                             load=np.stack([c[1] for c in cases]))
    assert np.all(np.asarray(inv.result) == 0), inv.result
    for k in (1, 2):
        for name, atol in (("inputs", 1e-9), ("corrected", 1e-9), ("hinge_stress", 1e-6),
                           ("strut_stress", 1e-6), ("actuator_forces", 1e-7)):
            base, turned = np.asarray(getattr(inv, name))[0], np.asarray(getattr(inv, name))[k]
            np.testing.assert_allclose(turned, np.roll(base, 2 * k, axis=0), atol=atol,
                                       rtol=0, err_msg=f"{name}, turn {k}")
    # The case is not symmetric by itself (else the check above could not fail).
    assert np.ptp(np.asarray(inv.inputs)[0]) > 0.1


def _turned_inverse(design, pose, load, angle):
    """The inverse solve of the whole problem turned about z by `angle`: the limb meshes' base
    points, slider directions, platform points and frames, the pose and the wrench. A `Design`
    has no field for a turn of its attachment angles, so the turned mechanism is built from its
    limb mesh (the library's own Newton, start and condensation on it)."""
    mesh = limb_mod.limb_mesh(design)
    r = rotation.exp_so3(jnp.array([0.0, 0.0, 1.0]) * angle)
    mesh = mesh._replace(axes=r @ mesh.axes, base_points=mesh.base_points @ r.T,
                         slider_directions=mesh.slider_directions @ r.T,
                         platform_points=mesh.platform_points @ r.T)
    inputs = mech.kinematics.ik_one(design, pose)[0]   # scalars: the same in any frame
    centre = r @ (pose[:3] + jnp.array([0.0, 0.0, 1.0]) * mesh.home_height)
    rot = r @ rotation.euler_to_matrix(pose[3:]) @ r.T
    limbs = limb_mod.bent_state(mesh, inputs, centre, rot, design.elements_per_hinge)
    load = jnp.concatenate([r @ load[:3], r @ load[3:]])
    it = equilibrium.mesh_newton("inverse", mesh, (limbs, inputs, centre, rot, jnp.zeros(6)), load,
                             mech.SolverConfig())
    return it.x[1], it.converged


@pytest.mark.parametrize("layout", ["a", "b"])
def test_turning_the_whole_problem_changes_no_input(layout):
    # Frame invariance: the equations of an isotropic elastic structure do not know where x
    # points. The same mechanism, pose and wrench turned about z by arbitrary angles must need
    # the same slider inputs (scalars along each slider), to the solver's tolerance.
    d = mech.paper_design(layout)
    angles = jnp.array([0.0, 0.37, 2.0, -1.1])
    inputs, ok = jax.jit(jax.vmap(_turned_inverse, in_axes=(None, None, None, 0)))(
        d, jnp.asarray(POSE), jnp.asarray(LOAD), angles)
    assert np.all(np.asarray(ok))
    inputs = np.asarray(inputs)
    np.testing.assert_allclose(inputs[1:], np.broadcast_to(inputs[0], (3, 6)), atol=1e-9, rtol=0)
    # ... and the untouched mesh is the library's own inverse solve.
    ref = mech.solve_inverse(d, POSE, load=LOAD)
    np.testing.assert_allclose(inputs[0], np.asarray(ref.inputs), atol=1e-9, rtol=0)


REC_LOAD = np.array([5.0, -3.0, -27.0, 0.0, 0.0, 0.0])  # a force at the centre: no load stiffness
REC_POSE = np.array([1.2, -0.7, 0.5, *np.deg2rad([0.8, -0.6, 1.0])])
REC_STEPS = np.array([1.0, 1.0, 1.0, 30.0, 30.0, 30.0])  # N and N*mm


def _compliance(forward, load, steps):
    """Central-difference compliance (6, 6): the spatial displacement of `forward(loads)` per
    unit wrench component, columns Fx .. Mz."""
    loads = [load + s * h * e for e, h in zip(np.eye(6), steps) for s in (1.0, -1.0)]
    eqs = forward(np.stack(loads))
    return np.stack([_spatial(eqs[2 * j + 1], eqs[2 * j]) / (2 * steps[j]) for j in range(6)],
                    axis=1)


def _scaled_error(c, k, radius):
    # Rotations to mm at the platform radius, so that the blocks compare in one unit.
    t = np.diag([1.0, 1.0, 1.0, radius, radius, radius])
    exact = t @ np.linalg.inv(k) @ t
    return np.abs(t @ c @ t - exact).max() / np.abs(exact).max()


@pytest.fixture(scope="module")
def loaded_equilibrium():
    d = mech.paper_design("a")
    inputs = np.asarray(mech.rigid_ik(d, REC_POSE)[0])
    eq = mech.solve_forward(d, inputs, load=REC_LOAD)
    assert int(eq.result) == 0
    return d, inputs, eq


def test_reciprocity_stiffness_is_the_inverse_compliance(loaded_equilibrium):
    # Maxwell-Betti: a conservative elastic structure's stiffness is symmetric, and the
    # compliance measured by loading it (central differences of solve_forward in the wrench, at
    # a loaded equilibrium away from home) is its inverse.
    d, inputs, eq = loaded_equilibrium
    k = np.asarray(mech.stiffness_at(d, eq))
    assert np.abs(k - k.T).max() < 1e-9 * np.abs(k).max()

    def forward(loads):
        out = mech.solve_forward(d, np.broadcast_to(inputs, loads.shape), load=loads)
        assert np.all(np.asarray(out.result) == 0)
        return [_pick(out, i) for i in range(len(loads))]

    c = _compliance(forward, REC_LOAD, REC_STEPS)
    assert _scaled_error(c, k, float(d.platform_radius)) < 1e-6


@pytest.mark.slow
def test_reciprocity_against_opensees(loaded_equilibrium):
    # The same compliance measured in OpenSees (its corotational Euler-Bernoulli elements: our
    # PLAIN_COROTATIONAL model) against our stiffness at the same loaded equilibrium. Larger steps
    # than ours: OpenSees stops at a 1e-10 increment norm. Its stiff-spoke platform adds 1.1e-5
    # of compliance (mechanism/fe.py).
    need_fe_code(fe.opensees_available(), "openseespy")
    d, inputs, _ = loaded_equilibrium
    eq = mech.solve_forward(d, inputs, load=REC_LOAD, model=mech.PLAIN_COROTATIONAL)
    k = np.asarray(mech.stiffness_at(d, eq))

    class _Pose:
        def __init__(self, pose):
            self.centre = pose[:3]
            self.rotation = np.asarray(rotation.euler_to_matrix(jnp.asarray(pose[3:])))

    def forward(loads):
        sols = [fe.opensees_forward(d, inputs, load) for load in loads]
        assert all(s.converged for s in sols)
        return [_Pose(s.pose) for s in sols]

    c = _compliance(forward, REC_LOAD, 5 * REC_STEPS)
    assert _scaled_error(c, k, float(d.platform_radius)) < 1e-3


def test_energy_balance_of_a_load_increment(loaded_equilibrium):
    # Clapeyron, incrementally: the strain energy gained between two equilibria equals the work
    # of the load along the way, (w + dw / 2) . du by the trapezoidal rule, exact to second order
    # in dw: its error falls as dw^3 (8 times per halving), the endpoint rule w . du's as dw^2.
    d, inputs, eq0 = loaded_equilibrium
    dw = np.array([2.0, 1.5, -3.0, 40.0, -25.0, 30.0])
    eqs = mech.solve_forward(d, np.broadcast_to(inputs, (2, 6)),
                             load=np.stack([REC_LOAD + dw, REC_LOAD + dw / 2]))
    assert np.all(np.asarray(eqs.result) == 0)
    gained = np.asarray(mech.energy(d, eqs)) - float(mech.energy(d, eq0))
    trapezoid, endpoint = [], []
    for i, step in enumerate((dw, dw / 2)):
        du = _spatial(eq0, _pick(eqs, i))
        trapezoid.append(gained[i] - (REC_LOAD + 0.5 * step) @ du)
        endpoint.append(gained[i] - REC_LOAD @ du)
    assert abs(trapezoid[0]) < 1e-4 * abs(gained[0])
    assert 6.0 < trapezoid[0] / trapezoid[1] < 10.0, trapezoid
    assert 3.0 < endpoint[0] / endpoint[1] < 5.0, endpoint
    # The energy itself: positive, and zero in the unloaded home state (straight limbs).
    home = mech.solve_forward(d, np.zeros(6))
    assert float(mech.energy(d, eq0)) > 0 and abs(float(mech.energy(d, home))) < 1e-18


def _rotation_vector_pose(eq):
    rv = jax.vmap(rotation.log_so3)(jax.vmap(rotation.euler_to_matrix)(eq.pose[:, 3:]))
    return np.concatenate([np.asarray(eq.pose[:, :3]), np.asarray(rv)], axis=1)


def test_small_loads_at_home_are_odd_and_linear():
    # At home the limbs are straight and stress-free: the response to a wrench F is
    # C F + O(F^2) with C the linear model's compliance (the same beams, linearised), so +F and
    # -F give opposite displacements up to an even O(F^2) part, and the odd part is the linear
    # model's to O(F^3).
    d = mech.paper_design("b")
    f = np.array([3.0, -2.0, -5.0, 40.0, -60.0, 25.0])
    loads = np.stack([f, -f, 2 * f, -2 * f])
    eq = mech.solve_forward(d, np.zeros((4, 6)), load=loads)
    assert np.all(np.asarray(eq.result) == 0)
    u = _rotation_vector_pose(eq)
    lin = np.asarray(mech.linear_forward(d, np.zeros((2, 6)), load=loads[[0, 2]]))
    even1, even2 = np.abs(u[0] + u[1]).max(), np.abs(u[2] + u[3]).max()
    odd1, odd2 = (u[0] - u[1]) / 2, (u[2] - u[3]) / 2
    assert even1 < 1e-2 * np.abs(odd1).max()             # second order: small ...
    assert 3.5 < even2 / even1 < 4.5                     # ... and quadratic in F
    err1, err2 = np.abs(odd1 - lin[0]).max(), np.abs(odd2 - lin[1]).max()
    assert err1 < 1e-5 * np.abs(lin[0]).max()
    assert err2 > 2 * err1 or err2 < 1e-13                # not a first-order disagreement


def test_linear_inverse_round_trip_and_the_nonlinear_limit():
    d = mech.paper_design("a")
    pose = np.array([0.6, -0.4, 0.3, *np.deg2rad([0.4, -0.3, 0.5])])
    # The linear model's inverse and forward are one linear system solved both ways.
    inputs, _ = mech.linear_inverse(d, pose, load=LOAD)
    back = np.asarray(mech.linear_forward(d, inputs, load=LOAD))
    small = np.concatenate([pose[:3], np.asarray(rotation.log_so3(
        rotation.euler_to_matrix(jnp.asarray(pose[3:]))))])
    np.testing.assert_allclose(back, small, atol=1e-12, rtol=0)
    # Unloaded, it is the first-order expansion of the exact inverse: the gap falls as |pose|^2.
    poses = np.stack([pose, pose / 2])
    lin = np.asarray(mech.linear_inverse(d, poses)[0])
    exact = mech.solve_inverse(d, poses)
    assert np.all(np.asarray(exact.result) == 0)
    gaps = np.abs(lin - np.asarray(exact.inputs)).max(axis=1)
    assert gaps[0] < 0.05 * np.abs(lin[0]).max()
    assert 3.5 < gaps[0] / gaps[1] < 4.5, gaps
