"""The mechanism's masses: the limbs' consistent element masses and the rigid platform's.

Units: mass in t (N s^2 / mm, the unit of mm, N and s), lever arms in mm, so inertia in t*mm^2;
densities in t/mm^3 (`Material.density`; kg/m^3 at the edges, `units.KG_PER_M3`).

- Limbs: each element's consistent mass (`beam.consistent_mass`: Timoshenko or Euler-Bernoulli as
  the `BeamModel` says, with or without rotary inertia) in its local frame, turned into global
  axes by its corotated frame at the equilibrium, with respect to the same spatial increments
  as the tangent (`limb.exact_tangents`); the last element's second node carried by the platform
  (the lever of `beam.closed_form_tangent`).
- The platform: a rigid disc of `Design.platform_radius` r and `Design.platform_thickness` t in
  the strut material, its mid-plane through the attachment points and its centre of mass at the
  platform centre: mass pi r^2 t rho, inertia m (3 r^2 + t^2) / 12 about its x and y axes and
  m r^2 / 2 about z, turned with the platform.
- A payload: a point mass at the platform centre, no inertia of its own (`payload_kg`).
"""

import jax
import jax.numpy as jnp
import numpy as np

from ..beams import beam
from ..beams.section import circular
from ..core import batching
from ..core.units import KG
from ..design import Design


def check_densities(design: Design):
    """Raises ValueError where a concrete material density is not given (NaN, the default of
    `Material`); traced designs pass."""
    for name in ("hinge_material", "strut_material"):
        rho = getattr(design, name).density
        if not batching.is_traced(rho) and not np.all(np.isfinite(np.asarray(rho))):
            raise ValueError(f"Design.{name}.density is not given (NaN): the modal solves need "
                             "the mass of every part (Material(..., density=t/mm^3); kg/m^3 "
                             "times mechanism.core.units.KG_PER_M3)")


def _segment_masses(radius, material, length, n, model):
    section = circular(radius, material.poisson_ratio)
    m = beam.consistent_mass(section, length / n, material.density, material.youngs_modulus,
                             material.shear_modulus, model)
    return jnp.broadcast_to(m, (n, 12, 12))


def limb_element_masses(design: Design, model: beam.BeamModel = beam.BeamModel()):
    """The local consistent masses (n_e, 12, 12) of one limb's elements, base hinge, strut,
    platform hinge, meshed as `limb.limb_mesh` (t, t*mm, t*mm^2)."""
    nh, ns = design.elements_per_hinge, design.elements_per_strut
    hinge = _segment_masses(design.hinge_radius, design.hinge_material, design.hinge_length, nh,
                            model)
    strut = _segment_masses(design.strut_radius, design.strut_material, design.strut_length, ns,
                            model)
    return jnp.concatenate([hinge, strut, hinge])


def limb_masses(local, kinematics):
    """The limbs' element masses (6, n_e, 12, 12) in global axes at a state, from the local
    masses (n_e, 12, 12) and the state's `limb.element_kinematics` (corotated frames, levers):
    with respect to the spatial increments of the element nodes, the platform's (dx, dphi) for
    a node carried by it."""
    def one(m, kin):
        g = beam.to_global(m, kin.frame)
        carry = jax.vmap(beam.carry, in_axes=(1, None, None), out_axes=1)
        g = carry(g, kin.lever1, kin.lever2)
        return jax.vmap(beam.carry, in_axes=(0, None, None))(g, kin.lever1, kin.lever2)

    return jax.vmap(jax.vmap(one, in_axes=(0, 0)), in_axes=(None, 0))(local, kinematics)


def platform_body(design: Design):
    """The platform disc's mass (t) and principal inertias about its centre (3,) t*mm^2, in
    its own axes (x, y in its plane)."""
    r, t = design.platform_radius, design.platform_thickness
    m = jnp.pi * r**2 * t * design.strut_material.density
    lateral = m * (3 * r**2 + t**2) / 12
    return m, jnp.stack([lateral, lateral, m * r**2 / 2])


def platform_mass(design: Design, rotation, payload_kg=0.0):
    """The rigid platform's mass matrix (6, 6) about its centre in base axes, for the increments
    (dx mm, dphi rad) of the tangent: diag(m I, R J R^T), m the disc's plus the payload's (a
    point mass at the centre, kg), J the disc's inertia, R the platform rotation (3, 3)."""
    m, inertia = platform_body(design)
    total = m + jnp.asarray(payload_kg, jnp.float64) * KG
    rotary = rotation @ jnp.diag(inertia) @ rotation.T
    return jnp.zeros((6, 6)).at[:3, :3].set(total * jnp.eye(3)).at[3:, 3:].set(rotary)
