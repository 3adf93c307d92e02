"""The mechanism's tangent condensed limb by limb, and the Newton increment through it.

Each limb is a chain: slider, interior nodes 1 .. n_e - 1, platform. Its interior nodes are
eliminated from the slider end onwards (`linalg.chain_factor`), which leaves per limb a 6x6
platform stiffness with the sliders held and the platform force per unit slider input; the six
limbs then meet at the rigid platform. The increment solves the forward problem (unknown platform
motion) or the inverse one (unknown slider inputs, platform held).
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp

from . import linalg
from .rotation import skew


class Condensed(NamedTuple):
    """One limb's tangent condensed onto its slider input and the platform (see `condense`).

    Attributes:
        k_pp: (6, 6) platform stiffness with the slider held (N/mm, N, N*mm/rad blocks).
        k_ps: (6,) platform force per unit slider input (N/mm, N*mm/mm).
        s_inv: (n_e - 1, 6, 6) elimination factors of the interior nodes.
        c: (n_e - 1, 6, 6) elimination factors (`linalg.chain_factor`).
        z_s: (n_e - 1, 6) interior response to a unit slider input (negated).
    """

    k_pp: jax.Array
    k_ps: jax.Array
    s_inv: jax.Array
    c: jax.Array
    z_s: jax.Array


def condense(h, direction) -> Condensed:
    """Condenses one limb's interior nodes onto its slider input and the platform.

    Args:
        h: Element tangents (n_e, 12, 12) of the limb (its last element's second node carried
            by the platform: dofs of the platform centre).
        direction: Slider direction a (3,), unit.
    """
    diag = jnp.concatenate([h[:-1, 6:, 6:] + h[1:, :6, :6], h[-1:, 6:, 6:]])
    k_pp, s_inv, c = linalg.chain_factor(diag, h[1:, :6, 6:])
    slider = jnp.zeros(diag.shape[:2]).at[0].set(h[0, 6:, :3] @ direction)
    k_ps, z_s = linalg.chain_reduce(s_inv, c, slider[..., None])
    return Condensed(k_pp, k_ps[:, 0], s_inv, c, z_s[..., 0])


def moment_stiffness(load):
    """The load stiffness (6, 6) of a platform moment about fixed axes: [M]x / 2 in the rotation
    block (a moment M does work M . omega; its generalised force in the exponential coordinates
    is M + [M]x dphi / 2)."""
    return jnp.zeros((6, 6)).at[3:, 3:].set(0.5 * skew(load[3:]))


def increment(forward: bool, cond: Condensed, nodal, platform_extra, load_stiffness):
    """-K^-1 r through the condensation.

    Args:
        forward: Unknown platform motion dp (True) or slider inputs ds (False).
        cond: The six limbs' `Condensed` (leading axis 6).
        nodal: The limbs' nodal forces (6, n_e, 6) on nodes 1 .. n_e (interior, then each limb's
            share on the platform), N and N*mm.
        platform_extra: Force (6,) on the platform besides the limbs' (minus the load).
        load_stiffness: (6, 6) `moment_stiffness` of the load.

    Returns:
        (dq, ds, dp): interior increments (6, n_e - 1, 6), slider increments (6,) mm and platform
        increment (6,) [mm, rad]; the unknown that is not solved for is zero.
    """
    g_p, z = jax.vmap(lambda f, c: linalg.chain_reduce(c.s_inv, c.c, f[..., None]))(nodal, cond)
    platform = jnp.sum(g_p[..., 0], axis=0) + platform_extra
    if forward:
        dp = -linalg.small_solve(jnp.sum(cond.k_pp, axis=0) - load_stiffness, platform)
        ds = jnp.zeros(6)
    else:
        dp = jnp.zeros(6)
        ds = linalg.small_solve(cond.k_ps.T, -platform)
    z = -(z[..., 0] + cond.z_s * ds[:, None, None])
    dq = jax.vmap(linalg.chain_back, in_axes=(0, 0, None))(cond.c, z, dp)
    return dq, ds, dp
