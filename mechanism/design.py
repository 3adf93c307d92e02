"""The mechanism as data: `Material` and `Design` pytrees, the paper's two structures, validation.

Every physical number is a float64 leaf (differentiable); integers that set array shapes (mesh
sizes) are static metadata. Constructing a `Design` by hand validates concrete values and raises a
`ValueError` naming the field; JAX's own reconstructions of the pytree (inside `jit`, `vmap`,
`grad`, `tree_map`) bypass validation, because there the leaves are tracers or cotangents.
"""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from .reference import paper_tables
from .units import DEG


N_LIMBS = 6


def _pytree_dataclass(cls):
    """Registers a frozen dataclass as a pytree whose unflattening skips `__init__`.

    Fields with `metadata={"static": True}` are static (hashable, shape-setting); the rest are
    leaves. Unflattening must not validate: gradients and tracers travel in the same structure.
    """
    fields = dataclasses.fields(cls)
    data = tuple(f.name for f in fields if not f.metadata.get("static", False))
    meta = tuple(f.name for f in fields if f.metadata.get("static", False))

    def flatten_with_keys(obj):
        children = tuple((jax.tree_util.GetAttrKey(n), getattr(obj, n)) for n in data)
        return children, tuple(getattr(obj, n) for n in meta)

    def flatten(obj):
        return tuple(getattr(obj, n) for n in data), tuple(getattr(obj, n) for n in meta)

    def unflatten(aux, children):
        obj = object.__new__(cls)
        for n, v in zip(data, children, strict=True):
            object.__setattr__(obj, n, v)
        for n, v in zip(meta, aux, strict=True):
            object.__setattr__(obj, n, v)
        return obj

    jax.tree_util.register_pytree_with_keys(cls, flatten_with_keys, unflatten, flatten)
    return cls


def _static(default):
    return dataclasses.field(default=default, metadata={"static": True})


def _is_concrete(value) -> bool:
    return not isinstance(value, jax.core.Tracer) and isinstance(
        value, (int, float, np.ndarray, np.generic, jax.Array)
    )


def _as_float(obj, name, shape):
    """Stores field `name` as a float64 array of `shape`, if it is concrete; returns numpy copy."""
    value = getattr(obj, name)
    if not _is_concrete(value):
        return None
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(
            f"{type(obj).__name__}.{name} must have shape {shape}, got {array.shape}"
        )
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{type(obj).__name__}.{name} must be finite, got {array}")
    object.__setattr__(obj, name, jnp.asarray(array))
    return array


@_pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Material:
    """Isotropic linear-elastic material.

    Attributes:
        youngs_modulus: Young's modulus E in MPa (N/mm^2).
        poisson_ratio: Poisson's ratio nu, dimensionless, in (-1, 0.5).
    """

    youngs_modulus: jax.Array
    poisson_ratio: jax.Array

    def __post_init__(self):
        e = _as_float(self, "youngs_modulus", ())
        nu = _as_float(self, "poisson_ratio", ())
        if e is not None and not e > 0:
            raise ValueError(f"Material.youngs_modulus must be positive (MPa), got {float(e)}")
        if nu is not None and not -1.0 < nu < 0.5:
            raise ValueError(f"Material.poisson_ratio must lie in (-1, 0.5), got {float(nu)}")

    @property
    def shear_modulus(self):
        """G = E / (2 (1 + nu)) in MPa."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


@_pytree_dataclass
@dataclasses.dataclass(frozen=True)
class Design:
    """Geometry, materials and strokes of a six-limb flexure-hinge platform (6-PSS).

    Conventions (see `mechanism.geometry`): limb i is attached to the base at angle t_i measured from
    +y towards -x, t = [a/2, a/2 + b, 180 - b/2, 180 + b/2, -(a/2 + b), -a/2] with a = `alpha` and
    b = 120 deg - alpha; its platform point sits at angle t_i + `platform_offsets[i]`. Slider i moves
    along the unit vector [cos(phi) cos(tau), sin(phi) cos(tau), sin(tau)], phi = `slider_angles[i]`
    measured from +x towards +y, tau = `slider_tilts[i]` out of the base plane.

    Attributes:
        platform_radius: Moving platform radius r in mm.
        base_radius: Fixed platform radius R in mm.
        alpha: Angle of the short side in rad.
        platform_offsets: (6,) angular offsets d_i of the platform points in rad.
        slider_angles: (6,) in-plane direction of each slider in rad.
        slider_tilts: (6,) out-of-plane tilt of each slider in rad.
        hinge_radius: Flexure-hinge radius r_f in mm (solid circular section).
        hinge_length: Flexure-hinge length l_f in mm.
        strut_radius: Strut radius r_s in mm (solid circular section).
        strut_length: Strut length l_s in mm.
        hinge_material: Hinge `Material` (moduli in MPa).
        strut_material: Strut `Material` (moduli in MPa).
        stroke_min: Lower slider stroke limit in mm (relative to home).
        stroke_max: Upper slider stroke limit in mm (relative to home).
        elements_per_hinge: Static: beam elements per hinge in compliant models.
        elements_per_strut: Static: beam elements per strut in compliant models.
    """

    platform_radius: jax.Array
    base_radius: jax.Array
    alpha: jax.Array
    platform_offsets: jax.Array
    slider_angles: jax.Array
    slider_tilts: jax.Array
    hinge_radius: jax.Array
    hinge_length: jax.Array
    strut_radius: jax.Array
    strut_length: jax.Array
    hinge_material: Material
    strut_material: Material
    stroke_min: jax.Array
    stroke_max: jax.Array
    elements_per_hinge: int = _static(2)
    elements_per_strut: int = _static(1)

    def __post_init__(self):
        scalars = {}
        for name in (
            "platform_radius", "base_radius", "alpha", "hinge_radius", "hinge_length",
            "strut_radius", "strut_length", "stroke_min", "stroke_max",
        ):
            scalars[name] = _as_float(self, name, ())
        vectors = {
            name: _as_float(self, name, (N_LIMBS,))
            for name in ("platform_offsets", "slider_angles", "slider_tilts")
        }
        for name in ("hinge_material", "strut_material"):
            if not isinstance(getattr(self, name), Material):
                raise ValueError(f"Design.{name} must be a Material, got {type(getattr(self, name))}")
        for name in ("elements_per_hinge", "elements_per_strut"):
            n = getattr(self, name)
            if not isinstance(n, int) or isinstance(n, bool) or n < 1:
                raise ValueError(f"Design.{name} must be a positive int, got {n!r}")
        if any(v is None for v in (*scalars.values(), *vectors.values())):
            return  # traced values: nothing concrete to check
        _check_design(scalars, vectors)

    @property
    def limb_length(self):
        """Limb length L = 2 l_f + l_s in mm (straight, unloaded)."""
        return 2.0 * self.hinge_length + self.strut_length


def _check_design(s, v):
    for name in ("platform_radius", "base_radius", "hinge_radius", "hinge_length",
                 "strut_radius", "strut_length"):
        if not s[name] > 0:
            raise ValueError(f"Design.{name} must be positive (mm), got {float(s[name])}")
    if not 0 < s["alpha"] < 120 * DEG:
        raise ValueError(f"Design.alpha must lie in (0, 120) deg, got {float(s['alpha']) / DEG} deg")
    if not s["hinge_radius"] < s["strut_radius"]:
        raise ValueError(
            f"Design.hinge_radius ({float(s['hinge_radius'])} mm) must be smaller than "
            f"strut_radius ({float(s['strut_radius'])} mm): a hinge is thinner than its strut"
        )
    if not s["stroke_min"] < s["stroke_max"]:
        raise ValueError(
            f"Design.stroke_min ({float(s['stroke_min'])} mm) must be below "
            f"stroke_max ({float(s['stroke_max'])} mm)"
        )
    if not np.all(np.abs(v["slider_tilts"]) < 90 * DEG):
        raise ValueError(f"Design.slider_tilts must lie in (-90, 90) deg, got {v['slider_tilts'] / DEG}")
    # The limbs must bridge the horizontal gap between base and platform points at home.
    t = _attachment_angles_np(s["alpha"])
    base = s["base_radius"] * np.stack([-np.sin(t), np.cos(t)], axis=-1)
    tp = t + v["platform_offsets"]
    plat = s["platform_radius"] * np.stack([-np.sin(tp), np.cos(tp)], axis=-1)
    gap = np.linalg.norm(base - plat, axis=-1).max()
    length = 2 * s["hinge_length"] + s["strut_length"]
    if not length > gap:
        raise ValueError(
            f"Design.strut_length/hinge_length: the limb length 2 l_f + l_s = {length:.4g} mm is not "
            f"longer than the horizontal base-to-platform gap {gap:.4g} mm, so no home pose exists"
        )


def _attachment_angles_np(alpha):
    beta = 120 * DEG - alpha
    return np.array([alpha / 2, alpha / 2 + beta, np.pi - beta / 2, np.pi + beta / 2,
                     -(alpha / 2 + beta), -alpha / 2])


_PAPER_SLIDER_ANGLES_A = np.array([60.0, 240.0, 180.0, 0.0, -60.0, 120.0]) * DEG


@functools.cache
def _paper_table1():
    return paper_tables()["table1"]


def paper_design(layout: str, elements_per_hinge: int = 2, elements_per_strut: int = 1) -> Design:
    """The paper's structure (a) (two sliders per rail) or (b) (radial sliders), Table I values.

    Geometry as decoded in GEOMETRY.md: platform offsets d = +-10 deg alternating, Poisson's ratios
    0.30 (beryllium bronze hinges) and 0.33 (hard aluminium struts), strokes -5..+5 mm.

    Args:
        layout: "a" or "b".
        elements_per_hinge: beam elements per hinge in compliant models (static).
        elements_per_strut: beam elements per strut in compliant models (static).
    """
    if layout not in ("a", "b"):
        raise ValueError(f"layout must be 'a' or 'b', got {layout!r}")
    t1 = _paper_table1()
    alpha = t1["alpha_deg"] * DEG
    if layout == "a":
        slider_angles = _PAPER_SLIDER_ANGLES_A
    else:  # radial: a_i = B_i / |B_i| = [-sin t_i, cos t_i, 0], i.e. angle t_i + 90 deg
        slider_angles = _attachment_angles_np(alpha) + 90 * DEG
    return Design(
        platform_radius=float(t1["r"]),
        base_radius=float(t1["R"]),
        alpha=alpha,
        platform_offsets=np.array([10.0, -10.0, 10.0, -10.0, 10.0, -10.0]) * DEG,
        slider_angles=np.asarray(slider_angles),
        slider_tilts=np.zeros(N_LIMBS),
        hinge_radius=float(t1["hinge_radius"]),
        hinge_length=float(t1["hinge_length"]),
        strut_radius=float(t1["strut_radius"]),
        strut_length=float(t1["strut_length"]),
        hinge_material=Material(float(t1["E_hinge"]), 0.30),
        strut_material=Material(float(t1["E_strut"]), 0.33),
        stroke_min=-5.0,
        stroke_max=5.0,
        elements_per_hinge=elements_per_hinge,
        elements_per_strut=elements_per_strut,
    )


def stack_designs(designs) -> Design:
    """Stacks designs with equal static fields into one batched Design (leading axis), for vmap."""
    designs = list(designs)
    if not designs:
        raise ValueError("stack_designs needs at least one design")
    return jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *designs)


