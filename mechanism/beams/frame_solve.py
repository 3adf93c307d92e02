"""Static equilibrium of a frame of beams (`frame.Frame`) by the Newton driver, with load steps.

Rotational unknowns are updated multiplicatively (R <- exp(dphi) R, spatial increments), never by
adding rotation vectors. The converged state is differentiable (implicit function theorem) in
everything the frame and the loads are made of: section, moduli, node positions, loads.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..core import batching, implicit, pytree
from ..core.newton import SolverConfig, all_finite, newton
from ..core.rotation import exp_so3, skew
from ..core.solution import Solution
from . import frame as frame_mod


FRAME_CONFIG = SolverConfig(tangent="exact", refresh="always", max_backtracks=0)
"""Frames' default numerics: full Newton with the exact tangent and no line search. Any other
`SolverConfig` works too (`SolverConfig(load_steps=6)`, say): a config that leaves `nonmonotone`
None gets `FRAME_NONMONOTONE`."""

FRAME_NONMONOTONE = 4
"""The line search's non-monotone allowance for frames (`SolverConfig.nonmonotone`). A slender
beam's first Newton step from a straight state raises the residual (measured: 0.098 N to 188 N,
the axial force of the new bend) before the next steps remove it; a monotone backtracking line
search rejects that step and creeps (LINE_SEARCH_STALLED after 240 iterations on the 45-degree
bend of Bathe and Bolourchi under `SolverConfig(load_steps=6)`, measured); with 4 full steps
allowed to raise it, the same config converges in 50 iterations (full Newton: 13 in one step)."""


@pytree.dataclass
class FrameSolution(Solution):
    """Equilibrium of a frame: the statistics of `solution.Solution` (iterations summed over the
    load steps, residual in N and N*mm at the full load; `converged` only if every load step
    converged; result: MAX_ITERATIONS, NONFINITE or LINE_SEARCH_STALLED of any load step) and
    the `state` (`frame.FrameState`)."""

    state: frame_mod.FrameState


def _retract(state, delta, lam=1.0):
    d = lam * delta.reshape(-1, 6)
    rot = jax.vmap(exp_so3)(d[:, 3:])
    return frame_mod.FrameState(state.positions + d[:, :3], rot @ state.rotations)


def solve_frame(frame: frame_mod.Frame, fixed, forces, moments,
                config: SolverConfig = FRAME_CONFIG, initial=None) -> FrameSolution:
    """Static equilibrium of a frame under nodal loads, by Newton-Raphson with load steps.

    Args:
        frame: The frame (see `frame.make_frame`).
        fixed: (n, 6) bool, True where a dof is held at its reference value.
        forces: (n, 3) dead nodal forces in N.
        moments: (n, 3) nodal moments in N*mm about fixed spatial axes.
        config: Solver numerics (default `FRAME_CONFIG`); `load_steps` equal increments of the
            load; `tangent` exact (autodiff) or closed form; `nonmonotone` None means
            `FRAME_NONMONOTONE`.
        initial: Starting state (default: the rest state).

    Returns:
        FrameSolution at the full load. Differentiable (jax.grad, jvp) in the frame's arrays
        (nodes, axes, element properties) and the loads; zero derivatives where not converged.
    """
    initial = frame_mod.rest_state(frame) if initial is None else initial
    if config.nonmonotone is None:
        config = dataclasses.replace(config, nonmonotone=FRAME_NONMONOTONE)
    connectivity = tuple(map(tuple, np.asarray(frame.connectivity).tolist()))
    return _solve_frame_jit(frame.nodes, frame.axes, frame.props, jnp.asarray(fixed),
                            jnp.asarray(forces, jnp.float64), jnp.asarray(moments, jnp.float64),
                            initial, connectivity, config)


@functools.partial(batching.jit, static_argnames=("connectivity", "config"))
def _solve_frame_jit(nodes, axes, props, fixed, forces, moments, state0, connectivity, config):
    live = frame_mod.Frame(nodes, np.array(connectivity), axes, props)
    live_load = jnp.concatenate([forces, moments], axis=1).reshape(-1)
    frame, load, moments_v = jax.lax.stop_gradient((live, live_load, moments))
    free = ~fixed.reshape(-1)
    n = nodes.shape[0]
    # A moment M about a fixed axis does work M . omega, omega = J_l(dphi) d(dphi)/dt the spatial
    # angular velocity; its generalised force J_l^T M = M + [M]x dphi / 2 gives load stiffness [M]x/2.
    rows = 6 * np.arange(n)[:, None, None] + 3 + np.arange(3)[None, :, None]
    cols = 6 * np.arange(n)[:, None, None] + 3 + np.arange(3)[None, None, :]
    load_stiffness = jnp.zeros((6 * n, 6 * n)).at[rows, cols].set(
        jax.vmap(lambda m: 0.5 * skew(m))(moments_v))
    exact = config.tangent == "exact"

    def residual(state, lam):
        kin = frame_mod.element_kinematics(frame, state)
        return jnp.where(free, frame_mod.assemble_forces(frame, kin) - lam * load, 0.0), kin

    def linearise(state, kin, lam):
        k = frame_mod.assemble_tangent(frame, state, kin, exact) - lam * load_stiffness
        k = jnp.where(free[:, None] & free[None, :], k, jnp.diag(jnp.where(free, 0.0, 1.0)))
        return jax.scipy.linalg.lu_factor(k)

    def load_step(carry, lam):
        state, iterations, result = carry
        it = newton(lambda s: residual(s, lam), lambda s, kin: linearise(s, kin, lam),
                    lambda lu, r, _: -jax.scipy.linalg.lu_solve(lu, r), _retract, state, config)
        return (it.x, iterations + it.iterations, result | it.result), (it.residual, it.converged)

    lams = jnp.arange(1, config.load_steps + 1) / config.load_steps
    (state, iterations, result), (residuals, steps_ok) = jax.lax.scan(
        load_step, (state0, jnp.asarray(0), jnp.asarray(0, jnp.int32)), lams)
    converged = jnp.all(steps_ok)

    finite = all_finite(state)
    base = jax.tree_util.tree_map(lambda a, b: jnp.where(finite, a, b), state, state0)
    base = jax.lax.stop_gradient(base)
    delta = implicit.implicit_root(
        lambda d, a: _balance_at(frame_mod.Frame(a[0], live.connectivity, a[1], a[2]), a[3],
                                 a[4], a[5], d),
        jnp.zeros(6 * n), implicit.dense_tangent_solve,
        (nodes, axes, props, base, free.astype(jnp.float64), live_load), converged)
    state = _retract(base, delta)
    return FrameSolution(converged, result, iterations, residuals[-1], state)


def _balance_at(frame, base, free_mask, load, delta):
    """Out-of-balance forces (6n,) at `base` moved by `delta`; the fixed dofs' rows (free_mask 0)
    hold delta."""
    state = _retract(base, delta)
    force = frame_mod.assemble_forces(frame, frame_mod.element_kinematics(frame, state))
    return jnp.where(free_mask > 0, force - load, delta)
