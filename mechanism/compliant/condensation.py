"""The mechanism's tangent condensed limb by limb, and the Newton increment through it.

Each limb is a chain: slider, interior nodes 1 .. n_e - 1, platform. Its interior nodes are
eliminated from the slider end onwards (`linalg.chain_factor`), which leaves per limb a 6x6
platform stiffness with the actuators held and the platform force per unit input of one
actuator (the slider, or the strut's PZT extension); the six limbs then meet at the rigid
platform. The increment solves the forward problem (unknown platform motion) or an inverse one
(unknown actuator inputs, platform held): "inverse" for the sliders, "micro" for the extensions.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core import linalg
from ..core.rotation import skew


class Condensed(NamedTuple):
    """One limb's tangent condensed onto one actuator input and the platform (see `condense`).

    Attributes:
        k_pp: (6, 6) platform stiffness with the actuators held (N/mm, N, N*mm/rad blocks).
        k_pa: (6,) platform force per unit actuator input (N/mm, N*mm/mm).
        s_inv: (n_e - 1, 6, 6) elimination factors of the interior nodes.
        c: (n_e - 1, 6, 6) elimination factors (`linalg.chain_factor`).
        z_a: (n_e - 1, 6) interior response to a unit actuator input (negated).
    """

    k_pp: jax.Array
    k_pa: jax.Array
    s_inv: jax.Array
    c: jax.Array
    z_a: jax.Array


def slider_column(h, direction):
    """The derivative of a limb's nodal forces on nodes 1 .. n_e by its slider input, (n_e, 6)
    N/mm and N*mm/mm: the first element's coupling of node 1 to the slider end moving along the
    unit `direction` (3,)."""
    return jnp.zeros((h.shape[0], 6)).at[0].set(h[0, 6:, :3] @ direction)


def condense(h, actuator) -> Condensed:
    """Condenses one limb's interior nodes onto one actuator input and the platform.

    Args:
        h: Element tangents (n_e, 12, 12) of the limb (its last element's second node carried
            by the platform: dofs of the platform centre).
        actuator: The derivative (n_e, 6) of the nodal forces on nodes 1 .. n_e by the actuator
            input: `slider_column`, or `limb.extension_forces` for the strut's PZT.
    """
    diag = jnp.concatenate([h[:-1, 6:, 6:] + h[1:, :6, :6], h[-1:, 6:, 6:]])
    k_pp, s_inv, c = linalg.chain_factor(diag, h[1:, :6, 6:])
    k_pa, z_a = linalg.chain_reduce(s_inv, c, actuator[..., None])
    return Condensed(k_pp, k_pa[:, 0], s_inv, c, z_a[..., 0])


def moment_stiffness(load):
    """The load stiffness (6, 6) of a platform moment about fixed axes: [M]x / 2 in the rotation
    block (a moment M does work M . omega; its generalised force in the exponential coordinates
    is M + [M]x dphi / 2)."""
    return jnp.zeros((6, 6)).at[3:, 3:].set(0.5 * skew(load[3:]))


def increment(forward: bool, cond: Condensed, nodal, platform_extra, load_stiffness):
    """-K^-1 r through the condensation.

    Args:
        forward: Unknown platform motion dp (True) or actuator inputs ds (False: the actuator
            `cond` was condensed onto, sliders or extensions).
        cond: The six limbs' `Condensed` (leading axis 6).
        nodal: The limbs' nodal forces (6, n_e, 6) on nodes 1 .. n_e (interior, then each limb's
            share on the platform), N and N*mm.
        platform_extra: Force (6,) on the platform besides the limbs' (minus the load).
        load_stiffness: (6, 6) `moment_stiffness` of the load.

    Returns:
        (dq, ds, dp): interior increments (6, n_e - 1, 6), actuator increments (6,) mm and platform
        increment (6,) [mm, rad]; the unknown that is not solved for is zero.
    """
    g_p, z = jax.vmap(lambda f, c: linalg.chain_reduce(c.s_inv, c.c, f[..., None]))(nodal, cond)
    platform = jnp.sum(g_p[..., 0], axis=0) + platform_extra
    if forward:
        dp = -linalg.small_solve(jnp.sum(cond.k_pp, axis=0) - load_stiffness, platform)
        ds = jnp.zeros(6)
    else:
        dp = jnp.zeros(6)
        ds = linalg.small_solve(cond.k_pa.T, -platform)
    z = -(z[..., 0] + cond.z_a * ds[:, None, None])
    dq = jax.vmap(linalg.chain_back, in_axes=(0, 0, None))(cond.c, z, dp)
    return dq, ds, dp
