"""Rigid inverse and forward kinematics of the 6-PSS platform (pose <-> slider inputs).

A pose is [x, y, z in mm relative to home, rx, ry, rz in rad]; the platform centre sits at
[x, y, z0 + z] and the platform is rotated by Rz(rz) . Ry(ry) . Rx(rx). Slider i moves the base end
of limb i to B_i + s_i a_i; the rigid limb keeps its length L = 2 l_f + l_s.

Every public function takes one pose (shape (6,)) or a batch (shape (..., 6)) and maps over the
leading axes with `vmap`; `jax.vmap` over designs works as well (see `design.stack_designs`).
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import geometry
from .design import Design
from .newton import NewtonConfig, newton_solve
from .rotation import euler_to_matrix


class ForwardKinematics(NamedTuple):
    """Result of `rigid_fk` (batched like the inputs).

    Attributes:
        pose: Platform pose [mm, mm, mm, rad, rad, rad], shape (..., 6).
        converged: Whether Newton met the tolerance, shape (...).
        iterations: Newton iterations used, shape (...).
        residual: max_i | |limb_i| - L | in mm at the returned pose, shape (...).
    """

    pose: jax.Array
    converged: jax.Array
    iterations: jax.Array
    residual: jax.Array


def platform_points_world(design: Design, pose):
    """Platform attachment points p + Rot M_i in the base frame, mm, shape (6, 3), one pose."""
    centre = jnp.stack([pose[0], pose[1], geometry.home_height(design) + pose[2]])
    return centre[None, :] + geometry.platform_points(design) @ euler_to_matrix(pose[3:]).T


def _ik_roots(design: Design, pose):
    """Per limb the slider input of the closed-form IK (6,) mm and the discriminant of its
    quadratic (6,) mm^2 (negative: the limb cannot reach)."""
    s, real, disc = _ik_full(design, pose)
    return s, disc


def _ik_one(design: Design, pose):
    s, real, _ = _ik_full(design, pose)
    return s, real


def _ik_full(design: Design, pose):
    w = geometry.base_points(design) - platform_points_world(design, pose)
    a = geometry.slider_directions(design)
    b = jnp.sum(a * w, axis=-1)
    c = jnp.sum(w * w, axis=-1) - design.limb_length**2
    disc = b * b - c
    real = (disc >= 0) & jnp.isfinite(disc)
    root = jnp.sqrt(jnp.where(real, disc, 0.0))
    # Roots -b +- root; the small one as c / (large one) avoids cancellation.
    large = b + jnp.where(b >= 0, 1.0, -1.0) * root
    small = -c / jnp.where(large == 0, 1.0, large)
    small = jnp.where(large == 0, 0.0, small)
    # Without a real root, report the slider position closest to reach (finite, flagged).
    return jnp.where(real, small, -b), real, disc


def _limb_length_error(pose, args):
    design, inputs = args
    ends = geometry.base_points(design) + inputs[:, None] * geometry.slider_directions(design)
    vectors = platform_points_world(design, pose) - ends
    return jnp.sqrt(jnp.sum(vectors**2, axis=-1)) - design.limb_length


def _fk_one(design: Design, inputs, initial_pose, config):
    result = newton_solve(_limb_length_error, initial_pose, (design, inputs), config)
    return ForwardKinematics(result.x, result.converged, result.iterations, result.residual)


def _jacobian_one(design: Design, pose):
    return jax.jacfwd(lambda q: _ik_one(design, q)[0])(pose)


def _condition_one(design: Design, pose, length_scale):
    jac = _jacobian_one(design, pose)
    jac = jac.at[:, 3:].divide(length_scale)
    sv = jnp.linalg.svd(jac, compute_uv=False)
    return jnp.where(sv[-1] > 0, sv[0] / jnp.where(sv[-1] > 0, sv[-1], 1.0), jnp.inf)


_ik_batch = jax.jit(jax.vmap(_ik_one, in_axes=(None, 0)))
_fk_batch = jax.jit(jax.vmap(_fk_one, in_axes=(None, 0, 0, None)), static_argnums=3)
_jacobian_batch = jax.jit(jax.vmap(_jacobian_one, in_axes=(None, 0)))
_condition_batch = jax.jit(jax.vmap(_condition_one, in_axes=(None, 0, None)))


def _check_finite(name, x):
    """Raises for non-finite concrete input; traced input passes (the traced path flags instead)."""
    if isinstance(x, jax.core.Tracer):
        return
    if not np.all(np.isfinite(np.asarray(x, dtype=np.float64))):
        raise ValueError(f"{name} contains non-finite values: {np.asarray(x)}")


def _is_traced(x):
    return isinstance(x, jax.core.Tracer)


def _as_batch(name, x):
    """(n, 6) flat batch and the leading shape; concrete input stays on the host (numpy)."""
    x = jnp.asarray(x, dtype=jnp.float64) if _is_traced(x) else np.asarray(x, dtype=np.float64)
    if x.ndim == 0 or x.shape[-1] != 6:
        raise ValueError(f"{name} must have shape (..., 6), got {x.shape}")
    _check_finite(name, x)
    return x.reshape(-1, 6), x.shape[:-1]


@functools.partial(jax.jit, static_argnums=1)
def _unbatch(tree, lead):
    """Leading axis of every leaf back to the shape `lead` (one compiled call, not one per leaf)."""
    return jax.tree_util.tree_map(lambda a: a.reshape(lead + a.shape[1:]), tree)


def rigid_ik(design: Design, pose):
    """Closed-form rigid inverse kinematics: pose -> slider inputs.

    s_i is the root of |B_i + s_i a_i - (p + Rot M_i)| = L with the smallest |s_i|.

    Args:
        design: The mechanism.
        pose: [x, y, z in mm relative to home, rx, ry, rz in rad], shape (6,) or (..., 6).

    Returns:
        (inputs, real): slider inputs in mm, shape (..., 6), and per-limb flags, True where the
        limb has a real solution. Where it has none, the input is the slider position that brings
        the limb end closest to reach (finite) and the flag is False.

    Raises:
        ValueError: for a pose of the wrong shape or with non-finite values.
    """
    poses, lead = _as_batch("pose", pose)
    return _unbatch(_ik_batch(design, poses), lead)


def rigid_fk(design: Design, inputs, initial_pose=None, config: NewtonConfig = NewtonConfig()):
    """Rigid forward kinematics: slider inputs -> pose, by Newton on the six loop closures.

    Args:
        design: The mechanism.
        inputs: Slider inputs in mm, shape (6,) or (..., 6).
        initial_pose: Starting pose (default: home), shape broadcastable to the inputs'.
        config: Newton tolerance (mm on limb length) and iteration caps.

    Returns:
        ForwardKinematics(pose, converged, iterations, residual).
    """
    flat, lead = _as_batch("inputs", inputs)
    if initial_pose is None:
        start = jnp.zeros_like(flat)
    else:
        start = jnp.broadcast_to(jnp.asarray(initial_pose, dtype=jnp.float64), lead + (6,))
        start, _ = _as_batch("initial_pose", start)
    return _unbatch(_fk_batch(design, flat, start, config), lead)


def jacobian(design: Design, pose):
    """Inverse-kinematic Jacobian d(inputs)/d(pose), rows limbs, columns [x, y, z, rx, ry, rz].

    Units: mm/mm in the first three columns, mm/rad in the last three. Shape (..., 6, 6).
    """
    poses, lead = _as_batch("pose", pose)
    return _unbatch(_jacobian_batch(design, poses), lead)


def condition_number(design: Design, pose, length_scale=None):
    """2-norm condition number of the Jacobian, made dimensionless.

    The rotation columns are divided by `length_scale` (mm; default the platform radius r), so that
    a rotation counts as the displacement it causes at the platform rim. inf at a singularity.
    Shape (...).
    """
    poses, lead = _as_batch("pose", pose)
    scale = design.platform_radius if length_scale is None else jnp.asarray(length_scale)
    return _unbatch(_condition_batch(design, poses, scale), lead)


def within_stroke(design: Design, inputs):
    """Per-limb flags, True where stroke_min <= input <= stroke_max (inputs in mm, shape (..., 6))."""
    inputs = jnp.asarray(inputs)
    return (inputs >= design.stroke_min) & (inputs <= design.stroke_max)
