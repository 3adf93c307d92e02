"""The paper's linear stiffness model (its Eq. 1-7): small displacements about home.

The limbs are straight home limbs (about the as-built home for an as-built design) with the
linear 12x12 beam matrices (`beam.linear_stiffness`),
condensed limb by limb (`condensation`) onto the platform and the slider inputs. The platform
displacement is [x, y, z in mm, rotation vector in rad]. Compared with exact rigid IK this
reproduces what the paper reports as "corrected values" (see experiments/README.md).
"""

import functools

import jax
import jax.numpy as jnp

from ..beams import beam
from ..beams.beam import BeamModel
from ..core import batching
from ..core.rotation import euler_to_matrix, log_so3, skew
from ..design import Design
from ..kinematics import as_built_home, ik_one
from . import condensation, limb as limb_mod


def linear_system(design: Design, model: BeamModel = BeamModel()):
    """The condensed linear model about home: platform stiffness (6, 6) with the sliders held
    (N/mm, N, N*mm/rad blocks) and the platform force per unit slider input (6, 6) (columns:
    sliders; N/mm and N*mm/mm)."""
    mesh = limb_mod.limb_mesh(design, model)
    k_local = mesh.props.local_stiffness            # (n_e, 12, 12), or each limb's (6, n_e, ...)

    def limb_matrices(axes, lever, k_local):
        h = jax.vmap(lambda k: beam.to_global(k, axes))(k_local)
        # The platform end node moves with the platform: (dx, dphi) = [[I, -[m]x], [0, I]] dp.
        t = jnp.eye(12).at[6:9, 9:12].set(-skew(lever))
        return h.at[-1].set(t.T @ h[-1] @ t)

    levers = mesh.platform_points                           # about the (as-built) home
    if mesh.home_pose is not None:
        levers = levers @ euler_to_matrix(mesh.home_pose[3:]).T
    h = jax.vmap(limb_matrices, in_axes=(0, 0, limb_mod.limb_axes(mesh.props).local_stiffness))(
        mesh.axes, levers, k_local)
    columns = jax.vmap(condensation.slider_column)(h, mesh.slider_directions)
    condensed = jax.vmap(condensation.condense)(h, columns)
    return jnp.sum(condensed.k_pp, axis=0), condensed.k_pa.T


def _small_displacement(pose):
    return jnp.concatenate([pose[:3], log_so3(euler_to_matrix(pose[3:]))])


def _from_home(design, pose):
    """The platform displacement from the as-built home (`kinematics.as_built_home`)."""
    home = as_built_home(design)
    return jnp.concatenate([pose[:3] - home[:3],
                            log_so3(euler_to_matrix(pose[3:]) @ euler_to_matrix(home[3:]).T)])


@functools.partial(batching.jit, static_argnames=("model",))
def _linear_inverse(design, poses, loads, model):
    k_pp, k_ps = linear_system(design, model)
    if design.as_built:
        dp = jax.vmap(lambda p: _from_home(design, p))(poses)
    else:
        dp = jax.vmap(_small_displacement)(poses)
    inputs = jnp.linalg.solve(k_ps, (loads - dp @ k_pp.T).T).T
    rigid = jax.vmap(lambda p: ik_one(design, p)[0])(poses)
    return inputs, inputs - rigid


@functools.partial(batching.jit, static_argnames=("model",))
def _linear_forward(design, inputs, loads, model):
    k_pp, k_ps = linear_system(design, model)
    return jnp.linalg.solve(k_pp, (loads - inputs @ k_ps.T).T).T


def linear_inverse(design: Design, pose, load=None, model: BeamModel = BeamModel()):
    """The paper's linear stiffness model (Eq. 1-7) solved for the slider inputs of a pose
    (mm, rad) under a platform wrench (N, N*mm).

    Returns:
        (inputs, inputs - rigid_ik(pose)) in mm, shapes (..., 6).
    """
    flat, load, lead = batching.batch_with_load("pose", pose, load)
    return batching.unbatch(_linear_inverse(design, flat, load, model), lead)


def linear_forward(design: Design, inputs, load=None, model: BeamModel = BeamModel()):
    """Linear stiffness model: slider inputs (mm) and load (N, N*mm) -> platform displacement
    [dx, dy, dz in mm, rotation vector in rad] from home (the as-built home,
    `kinematics.as_built_home`, for an as-built design), shape (..., 6)."""
    flat, load, lead = batching.batch_with_load("inputs", inputs, load)
    return batching.unbatch(_linear_forward(design, flat, load, model), lead)


def min_eigenvalue(k):
    """Smallest eigenvalue of a symmetric matrix, with the derivative v^T dK v of its eigenvector
    v: well defined where the eigenvalue is repeated (the x-y pair of a three-fold design), where
    `jnp.linalg.eigh`'s own derivative divides by the zero gap."""
    k = 0.5 * (k + k.T)
    w, v = jnp.linalg.eigh(jax.lax.stop_gradient(k))
    v0 = v[:, 0]
    return w[0] + v0 @ (k - jax.lax.stop_gradient(k)) @ v0


def home_stiffness(design, load):
    """(smallest eigenvalue of the home stiffness `linear_system` with rotations scaled by the
    platform radius r, N/mm; |platform centre displacement| under `load` [N, N*mm] by that
    stiffness, mm): the stiffness measure of `optimize.objectives.Measures`."""
    k = linear_system(design)[0]
    scale = jnp.concatenate([jnp.ones(3), jnp.full(3, 1.0 / design.platform_radius)])
    stiffness = min_eigenvalue(k * scale[:, None] * scale[None, :])
    return stiffness, jnp.linalg.norm(jnp.linalg.solve(k, load)[:3])
