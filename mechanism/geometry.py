"""Design -> attachment points, slider directions, limb length and home height (pure functions).

Frames: the base frame o-xyz has its origin at the centre of the fixed platform, z up. Platform
points are given in the moving frame o'-x'y'z' centred on the moving platform. Lengths in mm.

The conventions the toolkit relies on, where the seed paper (Yun & Li) leaves them implicit; they
were worked out from its text and tables, and reproduce its rigid Table II numbers to 1e-4 mm:

- Attachment angles, measured from +y towards -x, with beta = 120 deg - alpha:
  t = [alpha/2, alpha/2 + beta, 180 - beta/2, 180 + beta/2, -(alpha/2 + beta), -alpha/2] deg.
  Base points B_i = R [-sin t_i, cos t_i, 0] (z = 0).
- Platform points (platform frame) M_i = r [-sin(t_i + d_i), cos(t_i + d_i), 0] with the
  platform offsets d = [+10, -10, +10, -10, +10, -10] deg for the paper's designs. The paper does
  not print d; it is the offset that gives its home height z0 = 71.03 mm with L = 100 mm, and its
  Table II.
- Each limb (base hinge, strut, platform hinge; L = 2 l_f + l_s) is straight at home from the
  slider end to the platform point, both hinges clamped along that line.
- Sliders move a limb's base end to B_i + s_i a_i. Structure (a), two sliders per rail:
  a = [1/2, sqrt(3)/2, 0], [-1/2, -sqrt(3)/2, 0], [-1, 0, 0], [1, 0, 0], [1/2, -sqrt(3)/2, 0],
  [-1/2, sqrt(3)/2, 0] (slider angles 60, 240, 180, 0, -60, 120 deg). Structure (b), radial:
  a_i = B_i / |B_i|. Any other direction (in-plane angle, tilt) is a `Design` field.
- Pose [x, y, z, rx, ry, rz]: the platform centre relative to home (mm, z from z0) and the
  rotation Rz(rz) Ry(ry) Rx(rx) (rad inside, deg in the paper's tables); platform point i sits at
  p + Rot M_i with p = [x, y, z0 + z] (`kinematics`).
- The paper's fourth Table II pose is printed [0 2 0 1 0 0], but its numbers are those of
  [0 2 0 0 0 1] (y = 2 mm, rz = 1 deg) under this convention; no other reading within +-2 mm and
  +-2 deg fits. `reference.paper_tables` holds both ("pose_printed", "pose").
- Table II's "input motions" are rigid IK plus the "corrected values", entry by entry.

As built (`Design`'s error fields, zero for the drawing): B_i and M_i carry their errors
(`base_points`, `platform_points`), the slider's zero offset is folded into B_i (the slider end at
input q_i is B_i + q_i a_i with B_i = B_i,drawn + dB_i + o_i a_i), limb i is L + dL_i long
(`limb_lengths`). The home height z0 and so the poses stay the drawing's.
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


def _drawn_base_points(design):
    return _on_circle(design.base_radius, attachment_angles(design))


def _drawn_platform_points(design):
    return _on_circle(design.platform_radius, attachment_angles(design) + design.platform_offsets)


def base_points(design: Design):
    """The slider ends of the limbs at zero input, base frame, mm, shape (6, 3): the drawing's
    B_i, plus (`design.as_built`) the `base_point_errors` and the `slider_offsets` along a_i."""
    if not design.as_built:
        return _drawn_base_points(design)
    return (_drawn_base_points(design) + design.base_point_errors
            + design.slider_offsets[..., None] * slider_directions(design))


def platform_points(design: Design):
    """Platform attachment points M_i in the platform frame, mm, shape (6, 3), with the
    `platform_point_errors` where `design.as_built`."""
    if not design.as_built:
        return _drawn_platform_points(design)
    return _drawn_platform_points(design) + design.platform_point_errors


def limb_lengths(design: Design):
    """Each limb's length L + dL_i = 2 l_f + l_s + `limb_length_errors`, mm: shape (6,), or the
    drawing's L, shape (), where not `design.as_built`."""
    if not design.as_built:
        return design.limb_length
    return design.limb_length + design.limb_length_errors


def slider_directions(design: Design):
    """Unit vectors a_i along which each slider moves, base frame, shape (6, 3)."""
    phi, tau = design.slider_angles, design.slider_tilts
    return jnp.stack([jnp.cos(phi) * jnp.cos(tau), jnp.sin(phi) * jnp.cos(tau), jnp.sin(tau)],
                     axis=-1)


def home_height(design: Design):
    """Height z0 of the platform centre above the base at the drawing's home, mm (the as-built
    error fields leave it alone: poses stay relative to the drawing's home).

    z0 = sqrt(L^2 - mean_i |B_i - M_i|_xy^2). For designs whose limbs all have the same horizontal
    gap (the paper's, and every three-fold symmetric one) every limb is then exactly L long at zero
    slider inputs; the paper's designs give z0 = 71.0303 mm.
    """
    gap = _drawn_base_points(design)[:, :2] - _drawn_platform_points(design)[:, :2]
    return jnp.sqrt(design.limb_length**2 - jnp.mean(jnp.sum(gap**2, axis=-1)))


def neighbour_distances(radius, angles):
    """Distances (mm) between neighbouring points at `angles` (rad, from +y towards -x) on a
    circle of `radius` (mm), in the order of the limbs (point i and i + 1, cyclic)."""
    gap = angles - jnp.roll(angles, -1)
    return 2.0 * radius * jnp.abs(jnp.sin(0.5 * gap))
