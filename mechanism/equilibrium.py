"""Nonlinear static solves: Newton-Raphson on frames of beams and on the six-limb mechanism.

Rotational unknowns are updated multiplicatively (R <- exp(dphi) R, spatial increments), never by
adding rotation vectors. Every solve reports `converged`, `iterations` and `residual` (max abs of
the out-of-balance forces in N and moments in N*mm).
"""

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import beam, frame as frame_mod, implicit, limb as limb_mod, linalg
from .design import N_LIMBS, Design
from .kinematics import _as_batch, _check_finite, _fk_one, _ik_one, _is_traced, _unbatch
from .newton import NewtonConfig
from .rotation import euler_to_matrix, exp_so3, log_so3, matrix_to_euler, skew


@dataclasses.dataclass(frozen=True)
class SolverConfig:
    """Numerics of the Newton-Raphson solves (hashable; static under jit).

    Attributes:
        method: "full" (the exact autodiff tangent every iteration: quadratic convergence,
            costly), "modified" (the paper's modified Newton-Raphson: the exact tangent kept
            over iterations, see `tangent_refresh`) or "corotated" (default: the closed-form
            tangent of `beam.corotated_stiffness`, exact but for second-order terms in the
            elements' local rotations; measured: as few iterations as "full"). All three solve
            the same exact equations (autodiff internal forces); only the path differs.
        tangent_refresh: For "corotated" and "modified": the first iterations, on which the
            tangent is rebuilt (and condensed); after them it is kept while each iteration cuts
            the residual at least tenfold, rebuilt when one does not. The default 3 covers a
            typical solve (3-4 iterations in the benchmark); hard ones (slender hinges, large
            rotations) rebuild as often as full Newton would.
        tol: Convergence when the max out-of-balance force (N) and moment (N*mm) is below tol.
        max_iterations: Cap on Newton iterations (per load step for frames).
        max_backtracks: Step halvings of the line search when a step raises the residual.
        load_steps: Load increments for `solve_frame` (continuation).
    """

    method: str = "corotated"
    tangent_refresh: int = 3
    tol: float = 1e-7
    max_iterations: int = 40
    max_backtracks: int = 8
    load_steps: int = 1

    def __post_init__(self):
        if self.method not in ("full", "modified", "corotated"):
            raise ValueError("SolverConfig.method must be 'full', 'modified' or 'corotated', "
                             f"got {self.method!r}")
        if not (isinstance(self.tangent_refresh, int) and self.tangent_refresh >= 1):
            raise ValueError("SolverConfig.tangent_refresh must be an int >= 1, got "
                             f"{self.tangent_refresh!r}")


class FrameSolution(NamedTuple):
    """Equilibrium of a frame: state, `converged`, total Newton `iterations`, final `residual`."""

    state: frame_mod.FrameState
    converged: jax.Array
    iterations: jax.Array
    residual: jax.Array


def _apply_increment(state, delta):
    d = delta.reshape(-1, 6)
    rot = jax.vmap(exp_so3)(d[:, 3:])
    return frame_mod.FrameState(state.positions + d[:, :3], rot @ state.rotations)


def solve_frame(frame: frame_mod.Frame, fixed, forces, moments,
                config: SolverConfig = SolverConfig(), initial=None) -> FrameSolution:
    """Static equilibrium of a frame under nodal loads, by Newton-Raphson with load steps.

    Args:
        frame: The frame (see `frame.make_frame`).
        fixed: (n, 6) bool, True where a dof is held at its reference value.
        forces: (n, 3) dead nodal forces in N.
        moments: (n, 3) nodal moments in N*mm about fixed spatial axes.
        config: Solver numerics; `load_steps` equal increments of the load.
        initial: Starting state (default: the rest state).

    Returns:
        FrameSolution at the full load.
    """
    initial = frame_mod.rest_state(frame) if initial is None else initial
    connectivity = tuple(map(tuple, frame.connectivity.tolist()))
    return _solve_frame_jit(frame.nodes, frame.axes, frame.props, jnp.asarray(fixed),
                            jnp.asarray(forces), jnp.asarray(moments), initial, connectivity,
                            config)


@functools.partial(jax.jit, static_argnames=("connectivity", "config"))
def _solve_frame_jit(nodes, axes, props, fixed, forces, moments, state0, connectivity, config):
    frame = frame_mod.Frame(nodes, np.array(connectivity), axes, props)
    fixed = fixed.reshape(-1)
    free = ~fixed
    load = jnp.concatenate([jnp.asarray(forces), jnp.asarray(moments)], axis=1).reshape(-1)
    moments = jnp.asarray(moments)
    # A moment M about a fixed axis does work M . omega, omega = J_l(dphi) d(dphi)/dt the spatial
    # angular velocity; its generalised force J_l^T M = M + [M]x dphi / 2 gives load stiffness [M]x/2.
    n = moments.shape[0]
    load_stiffness = jax.vmap(lambda m: jnp.zeros((6, 6)).at[3:, 3:].set(0.5 * skew(m)))(moments)
    load_stiffness = jax.scipy.linalg.block_diag(*[load_stiffness[i] for i in range(n)])

    def residual_and_tangent(state, lam):
        force, tangent = frame_mod.assemble(frame, state)
        r = jnp.where(free, force - lam * load, 0.0)
        k = tangent - lam * load_stiffness
        k = jnp.where(free[:, None] & free[None, :], k, jnp.diag(jnp.where(free, 0.0, 1.0)))
        return r, k

    def newton(carry, lam):
        state, total_it = carry
        r, k = residual_and_tangent(state, lam)
        k0 = k

        def cond(c):
            _, r, _, it = c
            return (jnp.max(jnp.abs(r)) > config.tol) & (it < config.max_iterations)

        def body(c):
            state, r, k, it = c
            k_use = k0 if config.method == "modified" else k
            delta = -jnp.linalg.solve(k_use, r)
            new = _apply_increment(state, delta)
            r_new, k_new = residual_and_tangent(new, lam)
            return new, r_new, k_new, it + 1

        state, r, _, it = jax.lax.while_loop(cond, body, (state, r, k, 0))
        res = jnp.max(jnp.abs(r))
        return (state, total_it + it), res

    lams = jnp.arange(1, config.load_steps + 1) / config.load_steps
    (state, iterations), residuals = jax.lax.scan(newton, (state0, 0), lams)
    converged = jnp.all(residuals <= config.tol)
    return FrameSolution(state, converged, iterations, residuals[-1])


# ---------------------------------------------------------------------------------------------
# The six-limb mechanism
# ---------------------------------------------------------------------------------------------


class Equilibrium(NamedTuple):
    """A solved equilibrium of the loaded mechanism (batched like the poses or inputs).

    Attributes:
        pose: Platform pose [x, y, z in mm from home, rx, ry, rz in rad], (6,).
        inputs: Slider inputs in mm, (6,).
        corrected: inputs - rigid_ik(pose), mm (6,): the paper's "corrected values".
        converged: Newton met the tolerance.
        iterations: Newton iterations used.
        residual: Max out-of-balance force (N) or moment (N*mm) at the returned state.
        hinge_stress: Peak von Mises stress of the base and platform hinge of each limb, (6, 2) MPa.
        actuator_forces: Force each slider exerts along its direction a_i, (6,) N.
        limbs: Interior node state (`limb.LimbState`).
        centre: Platform centre in the base frame, mm (3,).
        rotation: Platform rotation matrix (3, 3).
    """

    pose: jax.Array
    inputs: jax.Array
    corrected: jax.Array
    converged: jax.Array
    iterations: jax.Array
    residual: jax.Array
    hinge_stress: jax.Array
    actuator_forces: jax.Array
    limbs: "limb_mod.LimbState"
    centre: jax.Array
    rotation: jax.Array


def _wrench(load):
    if load is None:
        return np.zeros(6)
    return jnp.asarray(load, jnp.float64) if _is_traced(load) else np.asarray(load, np.float64)


class _Condensed(NamedTuple):
    """One limb's tangent condensed onto its slider input and the platform (see `_condense`)."""

    k_pp: jax.Array       # (6, 6) platform stiffness, sliders held
    k_ps: jax.Array       # (6,) platform force per unit slider input
    s_inv: jax.Array      # (n_e - 1, 6, 6) elimination factors of the interior nodes
    c: jax.Array          # (n_e - 1, 6, 6)
    z_s: jax.Array        # (n_e - 1, 6) interior response to a unit slider input (negated)


def _condense(h, direction):
    """Condenses one limb's interior nodes onto its slider input and the platform.

    The limb is a chain: slider, interior nodes 1 .. n_e - 1, platform; eliminated from the slider
    end onwards (`linalg.chain_factor`).

    Args:
        h: Element tangents (n_e, 12, 12) of the limb.
        direction: Slider direction a (3,).
    """
    diag = jnp.concatenate([h[:-1, 6:, 6:] + h[1:, :6, :6], h[-1:, 6:, 6:]])
    k_pp, s_inv, c = linalg.chain_factor(diag, h[1:, :6, 6:])
    slider = jnp.zeros(diag.shape[:2]).at[0].set(h[0, 6:, :3] @ direction)
    k_ps, z_s = linalg.chain_reduce(s_inv, c, slider[..., None])
    return _Condensed(k_pp, k_ps[:, 0], s_inv, c, z_s[..., 0])


def _limb_nodal(g):
    """One limb's element forces (n_e, 12) as nodal forces on nodes 1 .. n_e (n_e, 6): the
    interior nodes', then the limb's share on the platform."""
    return jnp.concatenate([g[:-1, 6:] + g[1:, :6], g[-1:, 6:]])


def _residual(element_forces, load):
    force = limb_mod.nodal_forces(element_forces)
    interior = force[:, 1:-1]
    platform = jnp.sum(force[:, -1], axis=0) - load
    return jnp.maximum(jnp.max(jnp.abs(interior)), jnp.max(jnp.abs(platform)))


def _condense_state(mesh, state, kinematics, exact):
    """Per-limb condensation of the tangent at `state`: exact (autodiff) or closed form (from the
    state's `limb.element_kinematics`)."""
    if exact:
        h = limb_mod.element_tangents(mesh, *state)[1]
    else:
        h = limb_mod.kinematic_tangents(mesh, kinematics)
    return jax.vmap(_condense)(h, mesh.slider_directions)


def _increment(forward, cond, nodal, platform_extra, moment_stiffness):
    """-K^-1 r through the condensation: r is the limbs' nodal forces (6, n_e, 6) on nodes
    1 .. n_e (interior, then each limb's platform share) plus `platform_extra` (6,) on the
    platform. Unknowns: interior increments dq (6, n_e - 1, 6) and the platform's dp (forward) or
    the slider inputs' ds (inverse); returns (dq, ds, dp) with the other one zero."""
    g_p, z = jax.vmap(lambda f, c: linalg.chain_reduce(c.s_inv, c.c, f[..., None]))(nodal, cond)
    platform = jnp.sum(g_p[..., 0], axis=0) + platform_extra
    if forward:
        dp = -linalg.small_solve(jnp.sum(cond.k_pp, axis=0) - moment_stiffness, platform)
        ds = jnp.zeros(6)
    else:
        dp = jnp.zeros(6)
        ds = linalg.small_solve(cond.k_ps.T, -platform)
    z = -(z[..., 0] + cond.z_s * ds[:, None, None])
    dq = jax.vmap(linalg.chain_back, in_axes=(0, 0, None))(cond.c, z, dp)
    return dq, ds, dp


def _apply(state, dq, ds, dp, lam=1.0):
    """The state moved by lam times the increments (rotations multiplicatively, spatial)."""
    limbs, inputs, centre, rotation = state
    rot = jax.vmap(jax.vmap(exp_so3))(lam * dq[..., 3:])
    limbs = limb_mod.LimbState(limbs.positions + lam * dq[..., :3], rot @ limbs.rotations)
    return limbs, inputs + lam * ds, centre + lam * dp[:3], exp_so3(lam * dp[3:]) @ rotation


def _moment_stiffness(load):
    return jnp.zeros((6, 6)).at[3:, 3:].set(0.5 * skew(load[3:]))


def _newton(problem, mesh, limbs, inputs, centre, rotation, load, config):
    """Newton-Raphson on the mechanism: problem "forward" (unknown platform) or "inverse"
    (unknown slider inputs, platform fixed)."""
    forward = problem == "forward"
    moment_stiffness = _moment_stiffness(load)
    exact = config.method != "corotated"
    refresh = None if config.method == "full" else config.tangent_refresh

    def condense(state, kinematics):
        return _condense_state(mesh, state, kinematics, exact)

    def step(force, cond):
        return _increment(forward, cond, jax.vmap(_limb_nodal)(force), -load, moment_stiffness)

    apply = _apply

    def forces(state):
        # (element forces, natural forces, kinematics): the kinematics serve the next tangent
        kinematics = limb_mod.element_kinematics(mesh, *state)
        return limb_mod.kinematic_forces(mesh, kinematics) + (kinematics,)

    state0 = (limbs, inputs, centre, rotation)
    force0 = forces(state0)
    res0 = _residual(force0[0], load)
    cond0 = jax.tree_util.tree_map(jnp.zeros_like,
                                   jax.eval_shape(condense, state0, force0[2]))

    def cond(carry):
        _, _, _, res, _, it = carry
        return (res > config.tol) & (it < config.max_iterations) & jnp.isfinite(res)

    def body(carry):
        state, force, condensed, res, res_prev, it = carry
        if refresh is None:
            condensed = condense(state, force[2])
        else:
            # The tangent and its condensation are rebuilt on the first `refresh` iterations and
            # whenever the last iteration cut the residual less than tenfold; otherwise kept
            # (the state hardly moves then). Forces are always exact and fresh.
            rebuild = (it < refresh) | (res > 0.1 * res_prev)
            condensed = jax.lax.cond(rebuild, condense, lambda *_: condensed, state, force[2])
        dq, ds, dp = step(force[0], condensed)

        def shrink(c):
            lam, _, _, k = c
            lam = 0.5 * lam
            trial = apply(state, dq, ds, dp, lam)
            f = forces(trial)
            return lam, trial, f, k + 1

        def worse(c):
            _, _, f, k = c
            r = _residual(f[0], load)
            return (~(r < res) | ~jnp.isfinite(r)) & (k < config.max_backtracks)

        trial = apply(state, dq, ds, dp, 1.0)
        _, state, force, _ = jax.lax.while_loop(worse, shrink, (1.0, trial, forces(trial), 0))
        return state, force, condensed, _residual(force[0], load), res, it + 1

    state, force, _, res, _, it = jax.lax.while_loop(
        cond, body, (state0, force0, cond0, res0, jnp.inf, 0))
    return state, force, res, it


def _finish(design, mesh, state, force, natural, res, it, config):
    limbs, inputs, centre, rotation = state
    pose = jnp.concatenate([centre - jnp.array([0.0, 0.0, 1.0]) * mesh.home_height,
                            matrix_to_euler(rotation)])
    rigid, _ = _ik_one(design, pose)
    stress = limb_mod.hinge_stresses(mesh, natural, design.elements_per_hinge)
    actuator = jnp.sum(force[:, 0, :3] * mesh.slider_directions, axis=1)  # element 0, node 0
    converged = (res <= config.tol) & jnp.all(jnp.isfinite(pose)) & jnp.all(jnp.isfinite(inputs))
    return Equilibrium(pose, inputs, inputs - rigid, converged, it, res, stress, actuator, limbs,
                       centre, rotation)


def _implicit_state(problem, design, target, load, element, base, converged):
    """The converged state `base` (finite) carrying implicit derivatives with respect to the
    design, the target (inputs for "forward", pose for "inverse") and the load.

    Unknowns are increments from `base`: of the interior nodes and of the platform (forward) or
    the slider inputs (inverse); the residual is the exact out-of-balance force. The tangent
    system is solved through the per-limb condensation of the closed-form tangent at `base`,
    refined against the exact linearisation (`implicit.refined_solve`).
    """
    forward = problem == "forward"
    limbs_b, inputs_b, centre_b, rotation_b = base = jax.lax.stop_gradient(base)

    def state_of(delta):
        dq, dx = delta
        mesh = limb_mod.limb_mesh(design, *element)
        limbs = _apply((limbs_b, inputs_b, centre_b, rotation_b), dq, jnp.zeros(6),
                       jnp.zeros(6))[0]
        if forward:
            return mesh, (limbs, target, centre_b + dx[:3], exp_so3(dx[3:]) @ rotation_b)
        centre = target[:3] + jnp.array([0.0, 0.0, 1.0]) * mesh.home_height
        return mesh, (limbs, inputs_b + dx, centre, euler_to_matrix(target[3:]))

    def residual(delta):
        mesh, state = state_of(delta)
        nodal = limb_mod.nodal_forces(limb_mod.element_forces(mesh, *state)[0])
        return nodal[:, 1:-1], jnp.sum(nodal[:, -1], axis=0) - load

    fixed_mesh = limb_mod.limb_mesh(jax.lax.stop_gradient(design), *element)
    cond = _condense_state(fixed_mesh, base, limb_mod.element_kinematics(fixed_mesh, *base),
                           exact=False)
    moment_stiffness = _moment_stiffness(jax.lax.stop_gradient(load))

    def approximate_solve(y):
        y_interior, y_platform = y
        nodal = jnp.concatenate([y_interior, jnp.zeros((N_LIMBS, 1, 6))], axis=1)
        dq, ds, dp = _increment(forward, cond, nodal, y_platform, moment_stiffness)
        return -dq, -(dp if forward else ds)

    # Zero increments built from the base state, so that under vmap they are batched like it
    # (an unbatched root with batched derivatives trips JAX's linearisation of jit).
    zero = (0.0 * jnp.concatenate([limbs_b.positions, limbs_b.positions], axis=-1),
            0.0 * inputs_b)
    delta = implicit.implicit_root(
        residual, zero, lambda g, y: implicit.refined_solve(g, y, approximate_solve, steps=3),
        converged)
    return state_of(delta)


def _solve_one(problem, design, target, load, config, element):
    """One forward or inverse solve: Newton on values (never differentiated), then the converged
    state with implicit derivatives, then the outputs (derivatives zero where not converged)."""
    fixed_design, fixed_target, fixed_load = jax.lax.stop_gradient((design, target, load))
    mesh = limb_mod.limb_mesh(fixed_design, *element)
    if problem == "forward":
        inputs = fixed_target
        fk = _fk_one(fixed_design, inputs, jnp.zeros(6), NewtonConfig())
        pose = fk.pose
    else:
        pose = fixed_target
        inputs, _ = _ik_one(fixed_design, pose)
    centre = pose[:3] + jnp.array([0.0, 0.0, 1.0]) * mesh.home_height
    rotation = euler_to_matrix(pose[3:])
    limbs = limb_mod.bent_state(mesh, inputs, centre, rotation, design.elements_per_hinge)
    start = (limbs, inputs, centre, rotation)
    state, force, res, it = _newton(problem, mesh, *start, fixed_load, config)
    finite = jnp.all(jnp.array([jnp.all(jnp.isfinite(a)) for a in jax.tree_util.tree_leaves(state)]))
    converged = (res <= config.tol) & finite
    base = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), state, start)
    mesh, state = _implicit_state(problem, design, target, load, element, base, converged)
    force, natural = implicit.reuse_value(
        lambda st, m: limb_mod.element_forces(m, *st)[:2], force[:2], state, mesh)
    eq = _finish(design, mesh, state, force, natural, res, it, config)
    return implicit.zero_derivatives_unless(eq.converged, eq)


def _forward_one(design, inputs, load, config, element):
    return _solve_one("forward", design, inputs, load, config, element)


def _inverse_one(design, pose, load, config, element):
    return _solve_one("inverse", design, pose, load, config, element)


CHUNK = 8  # poses solved together (vmap); chunks run one after another (lax.map): 8 measured
# fastest per pose on 2 CPU cores (4: +28 %, 16: +5 %, 32: +18 %)


def _chunked(one):
    """one(design, x, load, config, element) over a batch: vmap within chunks of CHUNK poses, a
    loop over the chunks (lax.map when traced; for concrete batches one compiled chunk called per
    chunk, `_in_chunks`), and the chunks spread over the local devices where there are several.

    One vmap over a large batch keeps every pose iterating until the slowest converges and builds
    tangents too large for the caches; chunks keep both small (measured in experiments.benchmark).
    On a CPU, XLA_FLAGS=--xla_force_host_platform_device_count=N (set before JAX starts) makes N
    devices of its cores: a batch of at least 2 N CHUNK concrete poses is then split N ways
    (pmap), measured 2.1x faster on 2 cores, since one device keeps about 1.2 cores busy.
    """
    batched = jax.vmap(one, in_axes=(None, 0, 0, None, None))

    def run(design, x, load, config, element):
        n = x.shape[0]
        size = min(CHUNK, n)
        pad = (-n) % size

        def split(a):
            a = jnp.concatenate([a, jnp.broadcast_to(a[:1], (pad,) + a.shape[1:])])
            return a.reshape((-1, size) + a.shape[1:])

        out = jax.lax.map(lambda c: batched(design, c[0], c[1], config, element),
                          (split(x), split(load)))
        return jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[2:])[:n], out)

    single = jax.jit(run, static_argnums=(3, 4))
    chunk = jax.jit(batched, static_argnums=(3, 4))
    spread = jax.pmap(run, in_axes=(None, 0, 0), static_broadcasted_argnums=(3, 4))

    def solve(design, x, load, config, element):
        devices = jax.local_device_count()
        n = x.shape[0]
        traced = any(_is_traced(a) for a in jax.tree_util.tree_leaves((design, x, load)))
        if traced or n == 1:
            return single(design, x, load, config, element)
        if devices == 1 or n < 2 * devices * CHUNK:
            return _in_chunks(chunk, design, x, load, config, element)
        pad = (-n) % devices
        x, load = (np.concatenate([a, np.broadcast_to(a[:1], (pad,) + a.shape[1:])])
                   for a in (np.asarray(x), np.asarray(load)))
        out = spread(design, x.reshape((devices, -1) + x.shape[1:]),
                     load.reshape((devices, -1) + load.shape[1:]), config, element)
        return jax.tree_util.tree_map(lambda a: a.reshape((-1,) + a.shape[2:])[:n], out)

    return solve


def _in_chunks(chunk, design, x, load, config, element):
    """A concrete batch through one compiled chunk of CHUNK poses (the last one padded), called
    once per chunk: any batch size reuses the same executable, where a batch compiled whole
    recompiles (about 10 s) for every new size. Dispatch is asynchronous, so the calls overlap."""
    n = x.shape[0]
    pad = (-n) % CHUNK
    x, load = (np.concatenate([a, np.broadcast_to(a[:1], (pad,) + a.shape[1:])])
               for a in (np.asarray(x), np.asarray(load)))
    parts = [chunk(design, x[i:i + CHUNK], load[i:i + CHUNK], config, element)
             for i in range(0, n + pad, CHUNK)]
    return jax.tree_util.tree_map(lambda *a: jnp.concatenate(a)[:n], *parts)


_forward_batch = _chunked(_forward_one)
_inverse_batch = _chunked(_inverse_one)


def _batch_with_load(name, x, load):
    flat, lead = _as_batch(name, x)
    load = _wrench(load)
    if load.shape[-1:] != (6,):
        raise ValueError(f"load must be a wrench [Fx, Fy, Fz N, Mx, My, Mz N*mm], got {load.shape}")
    _check_finite("load", load)
    xnp = jnp if _is_traced(load) else np
    load = xnp.broadcast_to(load, lead + (6,)).reshape(-1, 6)
    return flat, load, lead


def solve_forward(design: Design, inputs, load=None, config: SolverConfig = SolverConfig(),
                  shear: bool = True, bowing: bool = True) -> Equilibrium:
    """Platform equilibrium for given slider inputs under a platform load.

    Args:
        design: The mechanism; its mesh sizes set the limb discretisation.
        inputs: Slider inputs in mm, (6,) or (..., 6).
        load: Wrench [Fx, Fy, Fz in N, Mx, My, Mz in N*mm] at the platform centre, base axes
            (forces dead, moments about fixed axes); zero by default.
        config: Newton method, tolerance (N, N*mm) and iteration caps.
        shear: Timoshenko (True) or shear-rigid Euler-Bernoulli elements.
        bowing: Element strain with the bowing term (True, converges as h^4) or the plain
            corotational strain of most FE codes (False, h^2; for like-for-like FE checks).

    Returns:
        Equilibrium with `.pose`, `.converged`, `.iterations`, `.residual`, stresses, state.
        Differentiable (jax.grad, jvp, vmap, jit) in design, inputs and load by implicit
        differentiation at the converged state; where not converged the derivatives are zero,
        and where the last iterate is not finite the state returned is the starting one.
    """
    flat, load, lead = _batch_with_load("inputs", inputs, load)
    return _unbatch(_forward_batch(design, flat, load, config, (shear, bowing)), lead)


def solve_inverse(design: Design, pose, load=None, config: SolverConfig = SolverConfig(),
                  shear: bool = True, bowing: bool = True) -> Equilibrium:
    """Slider inputs that put the loaded, compliant platform exactly on a target pose.

    Args:
        design: The mechanism.
        pose: Target [x, y, z in mm from home, rx, ry, rz in rad], (6,) or (..., 6).
        load: Platform wrench [N, N*mm] as in `solve_forward`.
        config, shear, bowing: As in `solve_forward`.

    Returns:
        Equilibrium with `.inputs`, `.corrected` (= inputs - rigid_ik(pose), mm), `.converged`,
        `.iterations`, `.residual`, stresses, state; differentiable as in `solve_forward`.
    """
    flat, load, lead = _batch_with_load("pose", pose, load)
    return _unbatch(_inverse_batch(design, flat, load, config, (shear, bowing)), lead)


def _stiffness_of(design, eq, element):
    mesh = limb_mod.limb_mesh(design, *element)
    _, h = limb_mod.element_tangents(mesh, eq.limbs, eq.inputs, eq.centre, eq.rotation)
    k = jnp.sum(jax.vmap(_condense)(h, mesh.slider_directions).k_pp, axis=0)
    return implicit.zero_derivatives_unless(eq.converged, k)


def stiffness_at(design: Design, eq: Equilibrium, shear: bool = True, bowing: bool = True):
    """The platform's 6x6 stiffness (as `platform_stiffness`, sliders held) at an equilibrium
    already solved by `solve_forward` or `solve_inverse` with the same design and element
    switches; batched like `eq`, differentiable through its implicit derivatives.

    Returns:
        (..., 6, 6) stiffness: N/mm, N/rad, N*mm/mm, N*mm/rad blocks. Check `eq.converged`.
    """
    lead = jnp.shape(eq.converged)
    flat = jax.tree_util.tree_map(lambda a: jnp.reshape(a, (-1,) + jnp.shape(a)[len(lead):]), eq)
    return _stiffness_flat(design, flat, (shear, bowing)).reshape(lead + (6, 6))


@functools.partial(jax.jit, static_argnums=2)
def _stiffness_flat(design, eq, element):
    return jax.vmap(_stiffness_of, in_axes=(None, 0, None))(design, eq, element)


def platform_stiffness(design: Design, inputs=None, load=None,
                       config: SolverConfig = SolverConfig(), shear: bool = True,
                       bowing: bool = True):
    """The platform's 6x6 stiffness at the equilibrium for `inputs` (default zero: home) and
    `load`, from the exact tangent with the interior limb nodes condensed and the sliders held.

    Rows/columns: platform centre translation (mm) and spatial rotation increment (rad); blocks
    N/mm, N/rad, N*mm/mm, N*mm/rad. The compliance is its inverse.

    Returns:
        (stiffness (..., 6, 6), converged (...)).
    """
    inputs = np.zeros(6) if inputs is None else inputs
    eq = solve_forward(design, inputs, load, config, shear, bowing)
    return stiffness_at(design, eq, shear, bowing), eq.converged


def _linear_system(design, shear):
    """Condensed small-displacement model about home: limb element matrices from
    `beam.linear_stiffness` in each limb's axes (Eq. 1-7 of the paper)."""
    mesh = limb_mod.limb_mesh(design, shear)
    k_local = mesh.props.local_stiffness                     # (n_e, 12, 12)

    def limb_matrices(axes, lever):
        h = jax.vmap(lambda k: beam.to_global(k, axes))(k_local)
        # The platform end node moves with the platform: (dx, dphi) = [[I, -[m]x], [0, I]] dp.
        t = jnp.eye(12).at[6:9, 9:12].set(-skew(lever))
        return h.at[-1].set(t.T @ h[-1] @ t)

    h = jax.vmap(limb_matrices)(mesh.axes, mesh.platform_points)
    condensed = jax.vmap(_condense)(h, mesh.slider_directions)
    return jnp.sum(condensed.k_pp, axis=0), condensed.k_ps.T


def _small_displacement(pose):
    return jnp.concatenate([pose[:3], log_so3(euler_to_matrix(pose[3:]))])


@functools.partial(jax.jit, static_argnames=("shear",))
def _linear_inverse(design, poses, loads, shear):
    k_pp, k_ps = _linear_system(design, shear)
    dp = jax.vmap(_small_displacement)(poses)
    inputs = jnp.linalg.solve(k_ps, (loads - dp @ k_pp.T).T).T
    rigid = jax.vmap(lambda p: _ik_one(design, p)[0])(poses)
    return inputs, inputs - rigid


@functools.partial(jax.jit, static_argnames=("shear",))
def _linear_forward(design, inputs, loads, shear):
    k_pp, k_ps = _linear_system(design, shear)
    return jnp.linalg.solve(k_pp, (loads - inputs @ k_ps.T).T).T


def linear_inverse(design: Design, pose, load=None, shear: bool = True):
    """The paper's linear stiffness model (Eq. 1-7) solved for the slider inputs of a pose.

    Small displacements about home: platform displacement [x, y, z, rotation vector], limb
    stiffness matrices of the straight home limbs. Compared with exact rigid IK this reproduces
    what the paper reports as "corrected values" (see experiments/README.md).

    Returns:
        (inputs, inputs - rigid_ik(pose)) in mm, shapes (..., 6).
    """
    flat, load, lead = _batch_with_load("pose", pose, load)
    return _unbatch(_linear_inverse(design, flat, load, shear), lead)


def linear_forward(design: Design, inputs, load=None, shear: bool = True):
    """Linear stiffness model: slider inputs (mm) and load -> platform displacement
    [dx, dy, dz in mm, rotation vector in rad], shape (..., 6)."""
    flat, load, lead = _batch_with_load("inputs", inputs, load)
    return _unbatch(_linear_forward(design, flat, load, shear), lead)
