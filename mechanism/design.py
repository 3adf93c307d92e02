"""The mechanism as data: `Material` and `Design` pytrees, the paper's two structures, validation.

Every physical number is a float64 leaf (differentiable); integers that set array shapes (mesh
sizes) are static metadata. Constructing a `Design` by hand validates concrete values and raises a
`ValueError` naming the field; JAX's own reconstructions of the pytree (inside `jit`, `vmap`,
`grad`, `tree_map`) bypass validation, because there the leaves are tracers or cotangents. There,
`design_margins` says in jnp, differentiably, how far a design is inside (or outside) the valid
set: the same rules that validation applies, in one place.
"""

import functools
import types

import jax
import jax.numpy as jnp
import numpy as np

from .core import pytree
from .core.units import DEG, KG_PER_M3
from .reference import paper_tables


N_LIMBS = 6

PZT_STROKE = 0.032
"""The default strut PZT stroke, mm: a PI PICMA P-885.91 multilayer stack, 5 x 5 x 36 mm (it fits
the paper's 8 mm strut; its diagonal is 7.1 mm), 32 um nominal displacement at 0 .. 100 V
(+-20 %), PI Ceramic catalogue "Piezoelectric Actuators" CAT128E, P-882 - P-888 PICMA stack
actuators. Run about its mid-stroke (50 V at home), it moves -16 .. +16 um."""


def _is_concrete(value) -> bool:
    return not isinstance(value, jax.core.Tracer) and isinstance(
        value, (int, float, np.ndarray, np.generic, jax.Array)
    )


def _as_float(obj, name, shape, allow_inf=False, allow_nan=False):
    """Stores field `name` as a float64 array of `shape`, if it is concrete; returns numpy copy."""
    value = getattr(obj, name)
    if not _is_concrete(value):
        return None
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(
            f"{type(obj).__name__}.{name} must have shape {shape}, got {array.shape}"
        )
    if not np.all(np.isfinite(array) | (allow_inf & (array == np.inf))
                  | (allow_nan & np.isnan(array))):
        raise ValueError(f"{type(obj).__name__}.{name} must be finite, got {array}")
    object.__setattr__(obj, name, jnp.asarray(array))
    return array


def _broadcast_scalar(obj, name, shape):
    """Field `name` broadcast to `shape` where it is a concrete scalar (a default)."""
    value = getattr(obj, name)
    if _is_concrete(value) and np.ndim(value) == 0:
        object.__setattr__(obj, name, np.full(shape, float(value)))


ERROR_FIELDS = {"base_point_errors": (N_LIMBS, 3), "platform_point_errors": (N_LIMBS, 3),
                "limb_length_errors": (N_LIMBS,), "slider_offsets": (N_LIMBS,),
                "hinge_radius_errors": (N_LIMBS, 2), "strut_stiffness_errors": (N_LIMBS,)}
"""The as-built error fields of `Design` and their shapes (mm; `strut_stiffness_errors`
relative)."""


@pytree.dataclass
class Material:
    """Isotropic linear-elastic material.

    Attributes:
        youngs_modulus: Young's modulus E in MPa (N/mm^2).
        poisson_ratio: Poisson's ratio nu, dimensionless, in (-1, 0.5).
        yield_strength: 0.2 % proof stress in MPa: a solve whose peak von Mises stress exceeds it
            is flagged OVER_STRESS (`solution.Result`). inf (the default) means none is given and
            nothing is flagged; the paper's designs carry cited values (`paper_design`).
        density: Mass density in t/mm^3 (the toolkit's units: 1 kg/m^3 = 1e-12 t/mm^3,
            `units.KG_PER_M3`); NaN (the default) means none is given, and the modal solves
            (`mechanism.compliant.modes`) refuse the design. The paper's designs carry cited values.
    """

    youngs_modulus: jax.Array
    poisson_ratio: jax.Array
    yield_strength: jax.Array = float("inf")
    density: jax.Array = float("nan")

    def __post_init__(self):
        e = _as_float(self, "youngs_modulus", ())
        nu = _as_float(self, "poisson_ratio", ())
        y = _as_float(self, "yield_strength", (), allow_inf=True)
        rho = _as_float(self, "density", (), allow_nan=True)
        if rho is not None and not (np.isnan(rho) or rho > 0):
            raise ValueError(f"Material.density must be positive (t/mm^3), got {float(rho)}")
        if e is not None and not e > 0:
            raise ValueError(f"Material.youngs_modulus must be positive (MPa), got {float(e)}")
        if nu is not None and not -1.0 < nu < 0.5:
            raise ValueError(f"Material.poisson_ratio must lie in (-1, 0.5), got {float(nu)}")
        if y is not None and not y > 0:
            raise ValueError(f"Material.yield_strength must be positive (MPa), got {float(y)}")

    @property
    def shear_modulus(self):
        """G = E / (2 (1 + nu)) in MPa."""
        return self.youngs_modulus / (2.0 * (1.0 + self.poisson_ratio))


@pytree.dataclass
class Design:
    """Geometry, materials and strokes of a six-limb flexure-hinge platform (6-PSS).

    Conventions (see `mechanism.geometry`): limb i is attached to the base at angle t_i measured
    from +y towards -x, t = [a/2, a/2 + b, 180 - b/2, 180 + b/2, -(a/2 + b), -a/2] with a = `alpha`
    and b = 120 deg - alpha; its platform point sits at angle t_i + `platform_offsets[i]`. Slider i
    moves along the unit vector [cos(phi) cos(tau), sin(phi) cos(tau), sin(tau)], phi =
    `slider_angles[i]` measured from +x towards +y, tau = `slider_tilts[i]` out of the base plane.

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
        strut_material: Strut `Material` (moduli in MPa); also the platform's material.
        stroke_min: Lower slider stroke limit in mm (relative to home).
        stroke_max: Upper slider stroke limit in mm (relative to home).
        extension_min, extension_max: The strut PZTs' extension limits in mm (relative to home,
            where the struts are at their nominal length): by default a catalogue stack of the
            strut's size run about its mid-stroke, -0.016 .. +0.016 mm (`PZT_STROKE`).
        platform_thickness: Thickness t of the moving platform in mm, a rigid disc of radius
            `platform_radius` in the strut material, its mid-plane through the attachment points
            (its mass and inertia: `mechanism.compliant.mass.platform_mass`); default 10 mm.
        base_point_errors: (6, 3) as-built errors of the base points B_i, mm, base frame.
        platform_point_errors: (6, 3) as-built errors of the platform points M_i, mm, platform
            frame.
        limb_length_errors: (6,) as-built errors of each strut's length, mm (the hinges keep
            theirs): limb i is L + limb_length_errors[i] long.
        slider_offsets: (6,) as-built zero offsets of the sliders, mm: a slider at input q_i sits
            at B_i + (q_i + slider_offsets[i]) a_i.
        hinge_radius_errors: (6, 2) as-built errors of each hinge's radius, mm ([i, 0] limb i's
            slider-end hinge, [i, 1] its platform-end hinge): their stiffness and stress recovery
            (the masses keep the drawn radius: 1 % of radius is 2 % of a hinge's mass, some
            1e-4 of the limb's).
        strut_stiffness_errors: (6,) relative as-built errors of each strut's axial stiffness EA
            (dimensionless: 0.01 is 1 % stiffer): what the hinges' shoulders and the joints add
            to a strut's axial compliance beyond the beam's (its bending and stress keep the
            drawn section).
            The error fields are zero by default (the drawing; a scalar is broadcast). Each
            limb is straight and stress-free between its as-built ends at the as-built home, the
            rigid pose of the as-built geometry at the drawing's home inputs (zero for the
            paper's designs); poses stay relative to the drawing's home (`geometry`).
        elements_per_hinge: Static: beam elements per hinge in compliant models.
        elements_per_strut: Static: beam elements per strut in compliant models.
        as_built: Static: whether the models carry the error fields. True where some error field
            is nonzero (or traced), whatever is given; a drawing (False) runs the models without
            them, so its numbers are those of the toolkit before they existed, bit for bit. Give
            True to differentiate with respect to zero error fields (calibration from the
            drawing).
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
    extension_min: jax.Array = -0.5 * PZT_STROKE
    extension_max: jax.Array = 0.5 * PZT_STROKE
    platform_thickness: jax.Array = 10.0
    base_point_errors: jax.Array = 0.0
    platform_point_errors: jax.Array = 0.0
    limb_length_errors: jax.Array = 0.0
    slider_offsets: jax.Array = 0.0
    hinge_radius_errors: jax.Array = 0.0
    strut_stiffness_errors: jax.Array = 0.0
    elements_per_hinge: int = pytree.static_field(2)
    elements_per_strut: int = pytree.static_field(1)
    as_built: bool = pytree.static_field(None)

    def __post_init__(self):
        scalars = {}
        for name in (
            "platform_radius", "base_radius", "alpha", "hinge_radius", "hinge_length",
            "strut_radius", "strut_length", "stroke_min", "stroke_max", "extension_min",
            "extension_max", "platform_thickness",
        ):
            scalars[name] = _as_float(self, name, ())
        vectors = {
            name: _as_float(self, name, (N_LIMBS,))
            for name in ("platform_offsets", "slider_angles", "slider_tilts")
        }
        errors = []
        for name, shape in ERROR_FIELDS.items():
            _broadcast_scalar(self, name, shape)
            errors.append(_as_float(self, name, shape))
        if self.as_built is not None and not isinstance(self.as_built, bool):
            raise ValueError(f"Design.as_built must be True, False or None, got {self.as_built!r}")
        # never False with errors (dataclasses.replace copies a drawing's False)
        object.__setattr__(self, "as_built", bool(self.as_built) or any(
            e is None or np.any(e != 0) for e in errors))
        for name in ("hinge_material", "strut_material"):
            if not isinstance(getattr(self, name), Material):
                raise ValueError(f"Design.{name} must be a Material, got {type(getattr(self, name))}")
        for name in ("elements_per_hinge", "elements_per_strut"):
            n = getattr(self, name)
            if not isinstance(n, int) or isinstance(n, bool) or n < 1:
                raise ValueError(f"Design.{name} must be a positive int, got {n!r}")
        if any(v is None for v in (*scalars.values(), *vectors.values())):
            return  # traced values: nothing concrete to check (design_margins does that)
        # numpy copies: eager jnp on the stored arrays would compile a kernel per operation
        # (0.7 s for the first design of a process, measured)
        host = types.SimpleNamespace(**scalars, **vectors, **{
            name: types.SimpleNamespace(**{k: np.asarray(v) for k, v in vars(m).items()})
            for name, m in (("hinge_material", self.hinge_material),
                            ("strut_material", self.strut_material))})
        margins = design_margins(host, np)
        for rule, message in _RULES.items():
            if not np.all(margins[rule] > 0):
                raise ValueError(message(scalars, vectors, margins[rule]))

    @property
    def limb_length(self):
        """Limb length L = 2 l_f + l_s in mm (straight, unloaded)."""
        return 2.0 * self.hinge_length + self.strut_length


def _rebuilt(design: Design, **fields) -> Design:
    """`design` with `fields` replaced, by the pytree's own unflattening (as JAX rebuilds
    designs: no validation, traceable)."""
    out = object.__new__(Design)
    for name, value in {**vars(design), **fields}.items():
        object.__setattr__(out, name, value)
    return out


def with_leaves(design: Design, values: dict) -> Design:
    """`design` with the leaves at the dotted paths of `values` replaced ("hinge_radius",
    "hinge_material.youngs_modulus"; the pytree's own unflattening, as JAX rebuilds designs: no
    validation, traceable, the static fields kept)."""
    paths, treedef = jax.tree_util.tree_flatten_with_path(design)
    names = [jax.tree_util.keystr(path, simple=True, separator=".") for path, _ in paths]
    unknown = set(values) - set(names)
    if unknown:
        raise ValueError(f"with_leaves: no design leaves {sorted(unknown)}")
    return jax.tree_util.tree_unflatten(treedef, [values.get(n, leaf) for n, (_, leaf)
                                                  in zip(names, paths, strict=True)])


def drawing(design: Design) -> Design:
    """`design` as drawn: its error fields zero and `as_built` False (traceable)."""
    return _rebuilt(design, as_built=False, **{
        name: jnp.zeros_like(jnp.asarray(getattr(design, name))) for name in ERROR_FIELDS})


def with_errors(design: Design, **errors) -> Design:
    """`design` with `as_built` True and the error fields given (arrays of their shapes,
    `ERROR_FIELDS`) replaced (traceable, no validation; the others kept): `with_errors(design)`
    is the drawing as an as-built machine with zero errors, differentiable in them."""
    unknown = set(errors) - set(ERROR_FIELDS)
    if unknown:
        raise ValueError(f"unknown error fields {sorted(unknown)}; expected {list(ERROR_FIELDS)}")
    return _rebuilt(design, as_built=True, **errors)


def attachment_angles(alpha, xp=jnp):
    """Angles t_i (rad) of the base attachment points, measured from +y towards -x, shape (6,):
    [a/2, a/2 + b, 180 - b/2, 180 + b/2, -(a/2 + b), -a/2] deg with a = alpha, b = 120 deg - a.
    `xp` is the array module (jnp, or numpy for host-side checks)."""
    beta = 120 * DEG - alpha
    return xp.stack([alpha / 2, alpha / 2 + beta, np.pi - beta / 2, np.pi + beta / 2,
                     -(alpha / 2 + beta), -alpha / 2])


def _plane_points(radius, angles, xp):
    return radius * xp.stack([-xp.sin(angles), xp.cos(angles)], axis=-1)


_POSITIVE = ("platform_radius", "base_radius", "hinge_radius", "hinge_length", "strut_radius",
             "strut_length", "platform_thickness")


def design_margins(design: Design, xp=jnp) -> dict:
    """Signed margins of every validity rule of a design: > 0 inside the valid set, 0 on its
    boundary, < 0 outside. Differentiable, usable under jit and vmap (xp=jnp); `Design`
    validation calls it with numpy. An optimiser keeps every margin >= 0.

    Rules (name: margin, unit):
        platform_radius, base_radius, hinge_radius, hinge_length, strut_radius, strut_length,
            platform_thickness: the value itself, mm (positive sizes);
        hinge_thinner: strut_radius - hinge_radius, mm (a hinge is thinner than its strut);
        alpha: min(alpha, 120 deg - alpha), rad (alpha in (0, 120) deg);
        slider_tilts: 90 deg - |tilt_i|, rad, shape (6,) (tilts in (-90, 90) deg);
        reach: L - max_i |B_i - M_i|_xy, mm (the limbs, L = 2 l_f + l_s, bridge the widest
            horizontal base-to-platform gap at home, so that a home pose exists);
        strokes: stroke_max - stroke_min, mm (ordered strokes);
        extensions: extension_max - extension_min, mm (an ordered PZT stroke);
        hinge_youngs_modulus, strut_youngs_modulus: E, MPa;
        hinge_poisson_ratio, strut_poisson_ratio: min(nu + 1, 0.5 - nu);
        hinge_yield_strength, strut_yield_strength: the yield strength, MPa.
    """
    m = {name: xp.asarray(getattr(design, name)) for name in _POSITIVE}
    m["hinge_thinner"] = design.strut_radius - design.hinge_radius
    m["alpha"] = xp.minimum(design.alpha, 120 * DEG - design.alpha)
    m["slider_tilts"] = 90 * DEG - xp.abs(design.slider_tilts)
    t = attachment_angles(design.alpha, xp)
    gap = (_plane_points(design.base_radius, t, xp)
           - _plane_points(design.platform_radius, t + design.platform_offsets, xp))
    length = 2 * design.hinge_length + design.strut_length
    m["reach"] = length - xp.max(xp.sqrt(xp.sum(gap * gap, axis=-1)))
    m["strokes"] = design.stroke_max - design.stroke_min
    m["extensions"] = design.extension_max - design.extension_min
    for part in ("hinge", "strut"):
        material = getattr(design, f"{part}_material")
        nu = material.poisson_ratio
        m[f"{part}_youngs_modulus"] = xp.asarray(material.youngs_modulus)
        m[f"{part}_poisson_ratio"] = xp.minimum(nu + 1.0, 0.5 - nu)
        m[f"{part}_yield_strength"] = xp.asarray(material.yield_strength)
    return m


def _positive(name):
    return lambda s, v, m: f"Design.{name} must be positive (mm), got {float(s[name])}"


# What validation says when a rule fails (materials validate themselves on construction).
_RULES = {
    **{name: _positive(name) for name in _POSITIVE},
    "alpha": lambda s, v, m: (f"Design.alpha must lie in (0, 120) deg, got "
                              f"{float(s['alpha']) / DEG} deg"),
    "hinge_thinner": lambda s, v, m: (
        f"Design.hinge_radius ({float(s['hinge_radius'])} mm) must be smaller than "
        f"strut_radius ({float(s['strut_radius'])} mm): a hinge is thinner than its strut"),
    "strokes": lambda s, v, m: (f"Design.stroke_min ({float(s['stroke_min'])} mm) must be below "
                                f"stroke_max ({float(s['stroke_max'])} mm)"),
    "extensions": lambda s, v, m: (
        f"Design.extension_min ({float(s['extension_min'])} mm) must be below extension_max "
        f"({float(s['extension_max'])} mm)"),
    "slider_tilts": lambda s, v, m: (f"Design.slider_tilts must lie in (-90, 90) deg, got "
                                     f"{v['slider_tilts'] / DEG}"),
    "reach": lambda s, v, m: (
        f"Design.strut_length/hinge_length: the limb length 2 l_f + l_s = "
        f"{2 * s['hinge_length'] + s['strut_length']:.4g} mm is not longer than the horizontal "
        f"base-to-platform gap {2 * s['hinge_length'] + s['strut_length'] - m:.4g} mm, so no "
        f"home pose exists"),
}


# Yield strengths (0.2 % proof stress, MPa), specification minima for round bar, the stock that
# flexure hinges and struts are turned from:
# - beryllium bronze C17200 (CuBe2) precipitation hardened (TF00 / AT): 125 ksi = 862 MPa,
#   ASTM B196/B196M (copper-beryllium alloy rod and bar), tensile requirements after
#   precipitation heat treatment;
# - hard aluminium, 2024-T4 (duralumin, the Chinese LY12 "hard aluminium" of the paper's
#   country): 42 ksi = 290 MPa, ASTM B211 (aluminium-alloy bar, rod and wire), 2024-T4 rod.
BERYLLIUM_BRONZE_YIELD = 862.0
HARD_ALUMINIUM_YIELD = 290.0

SAFETY_FACTOR = 1.5
"""Allowable hinge stress = yield strength / 1.5. The load is known (27 N, static), the yield is
a specification minimum (ASTM B196, `mechanism.design`), and the stresses are checked against two
FE codes to 1e-3: the uncertainty left is in the material and the making of a 0.6-4 mm hinge
(surface finish, stress concentration at the hinge's ends, which the beam model does not see).
1.5 is the upper end of the 1.25-1.5 that machine-design texts give for well-known materials
under well-known static loads (Juvinall and Marshek, Fundamentals of Machine Component Design,
Sec. 6.12); it is not a fatigue design, which cyclic positioning would need."""


def allowable_stress(design) -> jax.Array:
    """The allowable hinge stress, MPa: yield strength / `SAFETY_FACTOR`."""
    return design.hinge_material.yield_strength / SAFETY_FACTOR


def strut_allowable(design) -> jax.Array:
    """The allowable strut stress, MPa: the strut material's yield strength / `SAFETY_FACTOR`."""
    return design.strut_material.yield_strength / SAFETY_FACTOR


# Densities, kg/m^3 (converted to t/mm^3 in `paper_design`):
# - beryllium bronze C17200: 8250 kg/m^3 (0.298 lb/in^3), Materion, "Alloy 25 (C17200) strip"
#   technical data (physical properties), and ASM Handbook Vol. 2 (1990), "Properties of
#   wrought coppers and copper alloys", C17200: 8.25 g/cm^3;
# - hard aluminium: 2700 kg/m^3, aluminium's nominal density (ASM Handbook Vol. 2, "Properties of
#   pure metals", Al: 2.70 g/cm^3). 2024-T4 itself is 2780 kg/m^3 (ASM Handbook Vol. 2,
#   "Properties of wrought aluminum alloys", 2024): 3 % heavier struts and platform than the
#   default, which takes the round figure of most catalogues for aluminium.
BERYLLIUM_BRONZE_DENSITY_KG_M3 = 8250.0
HARD_ALUMINIUM_DENSITY_KG_M3 = 2700.0

_PAPER_SLIDER_ANGLES_A = np.array([60.0, 240.0, 180.0, 0.0, -60.0, 120.0]) * DEG


@functools.cache
def _paper_table1():
    return paper_tables()["table1"]


def paper_design(layout: str, elements_per_hinge: int = 2, elements_per_strut: int = 1) -> Design:
    """The paper's structure (a) (two sliders per rail) or (b) (radial sliders), Table I values.

    Geometry as decoded in `mechanism.geometry`: platform offsets d = +-10 deg alternating,
    Poisson's ratios
    0.30 (beryllium bronze hinges) and 0.33 (hard aluminium struts), strokes -5..+5 mm; yield
    strengths 862 MPa (beryllium bronze) and 290 MPa (hard aluminium), cited at
    `BERYLLIUM_BRONZE_YIELD`; densities 8250 and 2700 kg/m^3, cited at
    `BERYLLIUM_BRONZE_DENSITY_KG_M3`; a 10 mm thick platform.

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
        slider_angles = attachment_angles(alpha, np) + 90 * DEG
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
        hinge_material=Material(float(t1["E_hinge"]), 0.30, BERYLLIUM_BRONZE_YIELD,
                                BERYLLIUM_BRONZE_DENSITY_KG_M3 * KG_PER_M3),
        strut_material=Material(float(t1["E_strut"]), 0.33, HARD_ALUMINIUM_YIELD,
                                HARD_ALUMINIUM_DENSITY_KG_M3 * KG_PER_M3),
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
    statics = {(d.elements_per_hinge, d.elements_per_strut, d.as_built) for d in designs}
    if len(statics) > 1:
        raise ValueError("stack_designs needs equal static fields (elements_per_hinge, "
                         f"elements_per_strut, as_built), got {sorted(statics)}")
    return jax.tree_util.tree_map(lambda *leaves: jnp.stack(leaves), *designs)


