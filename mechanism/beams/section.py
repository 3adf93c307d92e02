"""Cross-sections of beams: area (mm^2), second moments and torsion constant (mm^4), shear factor."""

from typing import NamedTuple

import jax
import jax.numpy as jnp


class Section(NamedTuple):
    """Elastic section properties about the centroid, in the beam's local frame (x along the axis).

    Attributes:
        area: A in mm^2.
        inertia_y: I_y (bending about local y) in mm^4.
        inertia_z: I_z (bending about local z) in mm^4.
        torsion: Saint-Venant torsion constant J in mm^4.
        shear_factor_y, shear_factor_z: Timoshenko shear coefficients (dimensionless; shear area
            kappa A).
        outer_radius: Distance of the outermost fibre from the centroid in mm (stress recovery).
    """

    area: jax.Array
    inertia_y: jax.Array
    inertia_z: jax.Array
    torsion: jax.Array
    shear_factor_y: jax.Array
    shear_factor_z: jax.Array
    outer_radius: jax.Array


def circular(radius, poisson_ratio=0.3) -> Section:
    """Solid circular section of `radius` (mm).

    Shear coefficient kappa = 6 (1 + nu) / (7 + 6 nu) (Cowper, J. Appl. Mech. 33, 1966).
    """
    r = jnp.asarray(radius, dtype=jnp.float64)
    kappa = 6.0 * (1.0 + poisson_ratio) / (7.0 + 6.0 * poisson_ratio)
    inertia = jnp.pi * r**4 / 4.0
    return Section(jnp.pi * r**2, inertia, inertia, 2.0 * inertia, kappa, kappa, r)
