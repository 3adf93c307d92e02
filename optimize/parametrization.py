"""The optimiser's coordinates: an unconstrained vector u <-> a `Design` within bounds.

Each free quantity q with bounds [low, high] is q = low + (high - low) * sigmoid(u_q), so every
u gives a design inside its bounds, and `from_design` inverts the map (logit). Everything not
free is taken from a base design: by default the strokes (-5..+5 mm), the materials, the strut
and the mesh sizes (the 27 N load is the objectives' business, not the design's).

The slider in-plane angles are parametrised relative to the radial direction of their base
point (slider angle = t_i(alpha) + 90 deg + psi_i, t_i the attachment angle, `design`), so that a
slider turns with its attachment point when alpha moves: psi = 0 is structure (b), psi = -55 and
+55 deg alternating is structure (a).

Symmetry: "three_fold" (the default) gives each per-limb quantity (offsets, psi, tilts) one value
per member of a symmetric pair, limb 2k + c taking value c for k = 0, 1, 2 (the attachment angles
repeat every 120 deg, so the design is then invariant under a 120 deg turn, as both paper
layouts are); "per_limb" frees all six.

Box bounds keep each quantity in a range that can be made and fits (reasons below, `BOUNDS`).
What couples several quantities (clearance between neighbouring parts, limbs long enough to
reach, the validity rules of `mechanism.design_margins`) is a constraint of the optimisation,
not a bound: `to_design` therefore builds designs without `Design` validation, and the
optimiser keeps the margins >= 0.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from mechanism.core.units import DEG
from mechanism.design import N_LIMBS, Design, attachment_angles


@dataclasses.dataclass(frozen=True)
class Bound:
    """Bounds of a free quantity in internal units (mm, rad), and why."""

    low: float
    high: float
    unit: str
    reason: str


BOUNDS = {
    "platform_radius": Bound(10.0, 40.0, "mm", (
        "10 mm: six platform hinge clamps about 10 mm wide fit round a 63 mm circumference; "
        "40 mm: twice the paper's 20 mm and below the smallest base radius, so that the limbs "
        "lean inwards as in both paper layouts")),
    "base_radius": Bound(50.0, 130.0, "mm", (
        "50 mm: six slider stages about 25 mm wide fit at the alpha bounds' spacing (see "
        "alpha); 130 mm: the paper's 90 mm plus 40 mm, a base circle that fits a 300 mm plate")),
    "alpha": Bound(30.0 * DEG, 90.0 * DEG, "rad", (
        "neighbouring sliders on the short side (alpha) and on the long side (120 deg - alpha) "
        "stay 2 R sin(15 deg) = 26 mm apart or more at the smallest base radius, the width of a "
        "compact slider stage")),
    "platform_offsets": Bound(-15.0 * DEG, 15.0 * DEG, "rad", (
        "the paper's +-10 deg and half as much again; the clearance of neighbouring platform "
        "points couples the offsets with alpha and r and is a constraint")),
    "slider_angles": Bound(-90.0 * DEG, 90.0 * DEG, "rad", (
        "psi, from the radial direction: every direction with an inward or tangential "
        "component, both paper layouts ((b) 0, (a) +-55 deg); a bounded map needs an interval "
        "shorter than a turn")),
    "slider_tilts": Bound(-45.0 * DEG, 45.0 * DEG, "rad", (
        "inclined rails on wedge mounts up to 45 deg out of the base plane; the paper's lie "
        "in it (0)")),
    "hinge_radius": Bound(0.3, 2.0, "mm", (
        "0.3 mm: a 0.6 mm diameter, the thinnest hinge we take as makeable (turned or wire-cut "
        "beryllium bronze, slenderness l/d up to 80 at 24 mm); 2 mm: half the strut radius, so "
        "that the compliance stays in the hinges")),
    "hinge_length": Bound(4.0, 24.0, "mm", (
        "4 mm: no shorter than the thickest hinge's diameter, below which a hinge is no longer "
        "a beam (the model's elements); 24 mm: twice the paper's 12 mm, the hinges then under "
        "40 % of the limb with the 76 mm strut")),
}
"""The default bounds of every quantity that can be free (`Parametrization.free`): those of the
committed study (`optimize.study`), whose clearances were only the neighbouring points'
distances, so that these ranges did the work of the clearances."""

BUILDABLE_BOUNDS = {
    **BOUNDS,
    "platform_radius": Bound(10.0, 80.0, "mm", (
        "10 mm: six platform hinge clamps about 10 mm wide round a 63 mm circumference; 80 mm: "
        "a 160 mm disc (1.4 kg of aluminium at 10 mm), above which the platform's own mass "
        "outweighs the 2.752 kg payload; the limbs must leave its rim outwards and downwards "
        "(the clearances), which keeps it inside the base circle")),
    "alpha": Bound(5.0 * DEG, 115.0 * DEG, "rad", (
        "any split of the 120 deg sector that leaves two attachment angles distinct; how close "
        "two sliders may sit is the carriages' clearance (25 x 25 mm, swept along the travel)")),
    "platform_offsets": Bound(-45.0 * DEG, 45.0 * DEG, "rad", (
        "+-45 deg: the limbs' 2 mm clearance and the platform clamps' 10 mm decide how far a "
        "platform point may turn towards its neighbour")),
    "slider_tilts": Bound(-60.0 * DEG, 60.0 * DEG, "rad", (
        "a profile rail guide runs in any mounting attitude (its load ratings are given for "
        "every direction) on a wedge mount of up to 60 deg; the limbs' clearance from the base "
        "plane and the carriages' decide")),
}
"""Bounds from making, not from fitting (the buildable-design study): where the clearances
(`mechanism.analysis.clearance`, `optimize.objectives.Estimator.clearances`) constrain a quantity,
its bound is what can be made or fits; the rest as `BOUNDS`."""

PER_LIMB = ("platform_offsets", "slider_angles", "slider_tilts")
SYMMETRIES = ("three_fold", "per_limb")


def _radial(alpha):
    return attachment_angles(alpha) + 90.0 * DEG


def _wrap(angle):
    """An angle (rad) wrapped to [-pi, pi)."""
    return (angle + np.pi) % (2 * np.pi) - np.pi


@dataclasses.dataclass(frozen=True)
class Parametrization:
    """The map between u (a flat float64 vector) and designs (see the module docstring).

    Attributes:
        base: The design the fixed quantities come from (and the mesh sizes).
        free: Names of the free quantities, each a key of `bounds`.
        symmetry: "three_fold" or "per_limb" (for the per-limb quantities).
        bounds: Bounds per free quantity (default `BOUNDS`).
    """

    base: Design
    free: tuple = tuple(BOUNDS)
    symmetry: str = "three_fold"
    bounds: dict = dataclasses.field(default_factory=lambda: dict(BOUNDS))

    def __post_init__(self):
        object.__setattr__(self, "free", tuple(self.free))
        unknown = [name for name in self.free if name not in self.bounds]
        if unknown:
            raise ValueError(f"free quantities without bounds: {unknown} (known: "
                             f"{sorted(self.bounds)})")
        if len(set(self.free)) != len(self.free):
            raise ValueError(f"free quantities repeat: {self.free}")
        if self.symmetry not in SYMMETRIES:
            raise ValueError(f"symmetry must be one of {SYMMETRIES}, got {self.symmetry!r}")
        for name, bound in self.bounds.items():
            if not (math.isfinite(bound.low) and math.isfinite(bound.high)
                    and bound.low < bound.high):
                raise ValueError(f"bounds of {name} must be finite with low < high, got "
                                 f"{bound.low}, {bound.high}")

    def _width(self, name):
        if name not in PER_LIMB:
            return 1
        return 2 if self.symmetry == "three_fold" else N_LIMBS

    @property
    def size(self) -> int:
        """Length of u."""
        return sum(self._width(name) for name in self.free)

    @property
    def labels(self) -> list:
        """One label per entry of u: "hinge_radius", "slider_tilts[1]" (pair member 1 under
        three-fold symmetry, limb 1 per limb)."""
        out = []
        for name in self.free:
            width = self._width(name)
            out += [name] if name not in PER_LIMB else [f"{name}[{i}]" for i in range(width)]
        return out

    def values(self, u) -> dict:
        """The free quantities at u (internal units; per-limb ones with their own width; the
        slider angles as psi, from the radial direction)."""
        u = jnp.asarray(u, jnp.float64)
        if u.shape != (self.size,):
            raise ValueError(f"u must have shape ({self.size},), got {u.shape}")
        out, start = {}, 0
        for name in self.free:
            width, bound = self._width(name), self.bounds[name]
            q = bound.low + (bound.high - bound.low) * jax.nn.sigmoid(u[start:start + width])
            out[name] = q[0] if name not in PER_LIMB else q
            start += width
        return out

    def to_design(self, u) -> Design:
        """The design at u: differentiable, jit- and vmap-able; not validated (see the module
        docstring)."""
        values = self.values(u)
        fields = {}
        for name, q in values.items():
            if name in PER_LIMB:
                q = jnp.tile(q, N_LIMBS // q.shape[0]) if self.symmetry == "three_fold" else q
            fields[name] = q
        if "slider_angles" in fields:
            alpha = fields.get("alpha", self.base.alpha)
            fields["slider_angles"] = _radial(alpha) + fields["slider_angles"]
        return _replace_unchecked(self.base, fields)

    def from_design(self, design: Design) -> np.ndarray:
        """u with to_design(u) equal to `design` in its free quantities (to round-off).

        Raises:
            ValueError: a free quantity outside (or on) its bounds, per-limb values that are not
                three-fold symmetric under that symmetry, or fixed quantities that differ from
                the base design's.
        """
        for name in _FIELDS:
            if name not in self.free:
                a, b = np.asarray(getattr(design, name)), np.asarray(getattr(self.base, name))
                if not np.allclose(a, b, rtol=1e-12, atol=1e-12):
                    raise ValueError(f"{name} is fixed at the base design's {b}, got {a}")
        u = []
        for name in self.free:
            bound = self.bounds[name]
            q = np.asarray(getattr(design, name), np.float64)
            if name == "slider_angles":
                q = _wrap(q - np.asarray(_radial(jnp.asarray(design.alpha))))
            if name in PER_LIMB and self.symmetry == "three_fold":
                sectors = q.reshape(3, 2)
                spread = sectors - sectors[0]
                spread = np.abs(_wrap(spread) if name == "slider_angles" else spread)
                if np.max(spread) > 1e-9:
                    raise ValueError(f"{name} is not three-fold symmetric: {q} (limbs 2k + c "
                                     "must agree for k = 0, 1, 2)")
                q = sectors[0]
            fraction = (np.atleast_1d(q) - bound.low) / (bound.high - bound.low)
            if np.any(fraction <= 0) or np.any(fraction >= 1):
                raise ValueError(f"{name} = {q} {bound.unit} lies outside its bounds "
                                 f"({bound.low}, {bound.high}) {bound.unit}")
            u.append(np.log(fraction) - np.log1p(-fraction))
        return np.concatenate(u) if u else np.zeros(0)


_FIELDS = ("platform_radius", "base_radius", "alpha", "platform_offsets", "slider_angles",
           "slider_tilts", "hinge_radius", "hinge_length", "strut_radius", "strut_length",
           "stroke_min", "stroke_max")


def _replace_unchecked(design: Design, fields: dict) -> Design:
    """`design` with some top-level float fields replaced, without `Design` validation (the
    pytree's unflattening, as JAX itself rebuilds designs)."""
    paths, treedef = jax.tree_util.tree_flatten_with_path(design)
    leaves = []
    for path, leaf in paths:
        name = path[0].name
        leaves.append(jnp.asarray(fields[name], jnp.float64) if name in fields and len(path) == 1
                      else leaf)
    return jax.tree_util.tree_unflatten(treedef, leaves)
