"""Design -> attachment points, slider directions, limb length and home height (pure functions).

Frames: the base frame o-xyz has its origin at the centre of the fixed platform, z up. Platform
points are given in the moving frame o'-x'y'z' centred on the moving platform. Lengths in mm.
"""

import jax.numpy as jnp

from . import design as design_mod
from .design import Design


def attachment_angles(design: Design):
    """Angles t_i (rad) of the base attachment points, measured from +y towards -x, shape (6,)
    (`design.attachment_angles`)."""
    return design_mod.attachment_angles(design.alpha)


def _on_circle(radius, angles):
    return jnp.stack([-radius * jnp.sin(angles), radius * jnp.cos(angles),
                      jnp.zeros_like(angles)], axis=-1)


def base_points(design: Design):
    """Home positions B_i of the slider ends of the limbs in the base frame, mm, shape (6, 3)."""
    return _on_circle(design.base_radius, attachment_angles(design))


def platform_points(design: Design):
    """Platform attachment points M_i in the platform frame, mm, shape (6, 3)."""
    return _on_circle(design.platform_radius, attachment_angles(design) + design.platform_offsets)


def slider_directions(design: Design):
    """Unit vectors a_i along which each slider moves, base frame, shape (6, 3)."""
    phi, tau = design.slider_angles, design.slider_tilts
    return jnp.stack([jnp.cos(phi) * jnp.cos(tau), jnp.sin(phi) * jnp.cos(tau), jnp.sin(tau)],
                     axis=-1)


def home_height(design: Design):
    """Height z0 of the platform centre above the base at home, mm.

    z0 = sqrt(L^2 - mean_i |B_i - M_i|_xy^2). For designs whose limbs all have the same horizontal
    gap (the paper's, and every three-fold symmetric one) every limb is then exactly L long at zero
    slider inputs; the paper's designs give z0 = 71.0303 mm.
    """
    gap = base_points(design)[:, :2] - platform_points(design)[:, :2]
    return jnp.sqrt(design.limb_length**2 - jnp.mean(jnp.sum(gap**2, axis=-1)))
