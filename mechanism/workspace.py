"""Constant-orientation workspace: boundary by ray-casting from home, volume, extents, sections.

A platform position p (mm, relative to home) belongs to the workspace at orientation `orientation`
(rad) when every limb has a real rigid-IK solution and every slider input lies within
[stroke_min, stroke_max]. The boundary is found along rays from home (march, then bisection), and
the volume is the spherical integral V = int r(u)^3 / 3 dOmega over a Gauss-Legendre (in cos theta)
x trapezoid (in phi) product rule. This assumes the workspace is star-shaped about home; the
Monte-Carlo count `workspace_volume_monte_carlo` assumes nothing and is the independent check.

The ray-cast volume is differentiable in the design: each boundary distance is the root of the
margin of the constraint active there (a stroke limit, or a limb's reach), differentiated
implicitly (`implicit.implicit_root`), not through the march and bisection.
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import batching, implicit
from .design import Design
from .kinematics import ik_one


class Workspace(NamedTuple):
    """Ray-cast workspace at one orientation.

    Attributes:
        volume: Volume in mm^3.
        extents: (3, 2) [min, max] of x, y, z over the boundary samples, mm relative to home.
        bounded: False if some ray left the search radius `t_max` still inside (volume then too small).
        home_feasible: False if home itself is outside (then the volume is meaningless: 0).
        directions: (n, 3) unit ray directions.
        radii: (n,) distance from home to the boundary along each ray, mm.
        weights: (n,) solid-angle quadrature weights, sr (sum 4 pi).
    """

    volume: jax.Array
    extents: jax.Array
    bounded: jax.Array
    home_feasible: jax.Array
    directions: jax.Array
    radii: jax.Array
    weights: jax.Array


def is_feasible(design: Design, position, orientation):
    """True where `position` (mm from home, shape (3,)) is reachable at `orientation` (rad, (3,))."""
    s, real, _ = ik_one(design, jnp.concatenate([position, orientation]))
    return jnp.all(real & (s >= design.stroke_min) & (s <= design.stroke_max))


def default_search_radius(design: Design):
    """Search radius for rays, mm: twice the stroke span, about three times any reach seen."""
    return 2.0 * (design.stroke_max - design.stroke_min)


def _ray_exit(design, orientation, direction, t_max, n_march, n_bisect):
    """Distance (mm) from home to the first boundary crossing along `direction`, and whether found."""
    ts = t_max * jnp.arange(1, n_march + 1) / n_march
    inside = jax.vmap(lambda t: is_feasible(design, t * direction, orientation))(ts)
    first_out = jnp.argmin(inside)  # first False; 0 if all True (then `found` is False)
    found = ~jnp.all(inside)
    hi = jnp.where(found, ts[first_out], t_max)
    lo = jnp.where(first_out > 0, ts[first_out - 1], 0.0)

    def bisect(_, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        ok = is_feasible(design, mid * direction, orientation)
        return jnp.where(ok, mid, lo), jnp.where(ok, hi, mid)

    fixed = jax.lax.stop_gradient((design, orientation, direction))
    lo, hi = jax.lax.fori_loop(0, n_bisect, bisect, jax.lax.stop_gradient((lo, hi)))
    # The constraint that fails just outside is the active one; its margin is zero at the exit.
    active = jax.lax.stop_gradient(jax.nn.one_hot(jnp.argmin(_margins(*fixed, hi)), 18))
    exit_t = implicit.implicit_root(
        lambda t, a: jnp.sum(a[3] * _margins(*a[:3], t)), 0.5 * (lo + hi),
        lambda g, y, _: y / g(1.0), (design, orientation, direction, active), found)
    return jnp.where(found, exit_t, t_max), found


def _margins(design, orientation, direction, t):
    """Constraint margins at distance t (mm) along a ray, (18,), all in mm, negative where
    violated: stroke_max - s_i, s_i - stroke_min and the reach margin disc_i / (2 L)."""
    s, _, disc = ik_one(design, jnp.concatenate([t * direction, orientation]))
    return jnp.concatenate([design.stroke_max - s, s - design.stroke_min,
                            disc / (2.0 * design.limb_length)])


@functools.cache
def sphere_quadrature(n_theta: int, n_phi: int):
    """Directions (n, 3) and weights (n,) in sr: Gauss-Legendre in cos(theta), uniform in phi."""
    mu, w_mu = np.polynomial.legendre.leggauss(n_theta)
    phi = 2 * np.pi * (np.arange(n_phi) + 0.5) / n_phi
    mu_g, phi_g = np.meshgrid(mu, phi, indexing="ij")
    sin = np.sqrt(1 - mu_g**2)
    dirs = np.stack([sin * np.cos(phi_g), sin * np.sin(phi_g), mu_g], axis=-1).reshape(-1, 3)
    weights = (w_mu[:, None] * np.full(n_phi, 2 * np.pi / n_phi)[None, :]).reshape(-1)
    return dirs, weights


def _ray_radii(design, orientation, directions, t_max, n_march, n_bisect):
    return jax.vmap(lambda u: _ray_exit(design, orientation, u, t_max, n_march, n_bisect))(
        directions
    )


@functools.partial(batching.jit, static_argnames=("n_theta", "n_phi", "n_march", "n_bisect"))
def _workspace(design, orientation, t_max, n_theta, n_phi, n_march, n_bisect):
    dirs, weights = sphere_quadrature(n_theta, n_phi)
    axes = np.concatenate([np.eye(3), -np.eye(3)])
    all_dirs = jnp.asarray(np.concatenate([dirs, axes]))
    radii, found = _ray_radii(design, orientation, all_dirs, t_max, n_march, n_bisect)
    home_ok = is_feasible(design, jnp.zeros(3), orientation)
    radii = jnp.where(home_ok, radii, 0.0)
    points = radii[:, None] * all_dirs
    extents = jnp.stack([points.min(axis=0), points.max(axis=0)], axis=-1)
    r_quad = radii[: len(weights)]
    volume = jnp.sum(jnp.asarray(weights) * r_quad**3) / 3.0
    return Workspace(volume, extents, jnp.all(found), home_ok, jnp.asarray(dirs), r_quad,
                     jnp.asarray(weights))


def workspace(design: Design, orientation=(0.0, 0.0, 0.0), *, n_theta: int = 48, n_phi: int = 96,
              n_march: int = 64, n_bisect: int = 40, t_max=None) -> Workspace:
    """Constant-orientation workspace by ray-casting from home.

    Args:
        design: The mechanism; strokes from `design.stroke_min`, `design.stroke_max` (mm).
        orientation: Fixed platform angles [rx, ry, rz] in rad.
        n_theta, n_phi: Quadrature size (rays = n_theta * n_phi).
        n_march: Samples per ray before bisection (a boundary feature thinner than
            t_max / n_march along a ray can be stepped over).
        n_bisect: Bisection steps on the bracketing interval.
        t_max: Search radius in mm (default `default_search_radius`).

    Returns:
        Workspace (volume mm^3, extents mm, flags, the rays).
    """
    orientation = jnp.asarray(orientation, dtype=jnp.float64)
    if orientation.shape != (3,):
        raise ValueError(f"orientation must be [rx, ry, rz] in rad, got shape {orientation.shape}")
    t_max = default_search_radius(design) if t_max is None else jnp.asarray(t_max, jnp.float64)
    return _workspace(design, orientation, t_max, n_theta, n_phi, n_march, n_bisect)


def workspace_volume(design: Design, orientation=(0.0, 0.0, 0.0), **options):
    """Constant-orientation workspace volume in mm^3 (zero orientation by default).

    Keyword options are those of `workspace`. Raises ValueError when home is outside the strokes or
    a ray never left the search radius (the number would be wrong), where values are concrete.
    """
    ws = workspace(design, orientation, **options)
    if not isinstance(ws.bounded, jax.core.Tracer):
        if not bool(ws.home_feasible):
            raise ValueError("home pose is outside the workspace at this orientation: volume undefined")
        if not bool(ws.bounded):
            raise ValueError("the workspace reaches beyond the search radius t_max: raise t_max")
    return ws.volume


@functools.partial(batching.jit, static_argnames=("shape",))
def _count_feasible(design, orientation, lower, upper, key, shape):
    unit = jax.random.uniform(key, shape + (3,), dtype=jnp.float64)
    points = lower[None, :] + (upper - lower)[None, :] * unit
    return jnp.sum(jax.vmap(lambda p: is_feasible(design, p, orientation))(points))


@functools.partial(batching.jit, static_argnames=("n",))
def _grid_feasible(design, orientation, half_width, n):
    axis = jnp.linspace(-half_width, half_width, n)
    grid = jnp.stack(jnp.meshgrid(axis, axis, axis, indexing="ij"), axis=-1).reshape(-1, 3)
    return grid, jax.vmap(lambda p: is_feasible(design, p, orientation))(grid)


def workspace_volume_monte_carlo(design: Design, orientation=(0.0, 0.0, 0.0), *,
                                 n_samples: int = 2_000_000, seed: int = 0,
                                 chunk: int = 250_000, half_width=None):
    """Independent workspace volume by Monte-Carlo counting (no star-shape assumption).

    The sampling box is the bounding box of the feasible points of a coarse 61^3 grid over the cube
    [-half_width, half_width]^3 (default: the ray search radius), padded by one grid spacing.

    Returns:
        (volume, standard_error, box): volume and its one-sigma sampling error in mm^3, and the
        (3, 2) box in mm.
    """
    orientation = jnp.asarray(orientation, dtype=jnp.float64)
    h = float(default_search_radius(design) if half_width is None else half_width)
    n_grid = 61
    grid, ok = _grid_feasible(design, orientation, h, n_grid)
    grid, ok = np.asarray(grid), np.asarray(ok)
    if not ok.any():
        raise ValueError("no feasible point on the coarse grid: empty workspace")
    spacing = 2 * h / (n_grid - 1)
    lower = grid[ok].min(axis=0) - spacing
    upper = grid[ok].max(axis=0) + spacing
    key = jax.random.PRNGKey(seed)
    hits, done = 0, 0
    while done < n_samples:
        key, sub = jax.random.split(key)
        hits += int(_count_feasible(design, orientation, jnp.asarray(lower), jnp.asarray(upper),
                                    sub, (chunk,)))
        done += chunk
    box_volume = float(np.prod(upper - lower))
    p = hits / done
    return p * box_volume, box_volume * np.sqrt(p * (1 - p) / done), np.stack([lower, upper], -1)


def workspace_section(design: Design, plane: str = "xy", orientation=(0.0, 0.0, 0.0), *,
                      n_angles: int = 361, n_march: int = 64, n_bisect: int = 40, t_max=None):
    """Boundary of the workspace's section through home by the plane "xy", "xz" or "yz".

    Returns:
        (n_angles, 2) boundary points in mm, in the plane's two coordinates (a closed curve).
    """
    pairs = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}
    if plane not in pairs:
        raise ValueError(f"plane must be one of {sorted(pairs)}, got {plane!r}")
    i, j = pairs[plane]
    angle = np.linspace(0, 2 * np.pi, n_angles)
    dirs = np.zeros((n_angles, 3))
    dirs[:, i], dirs[:, j] = np.cos(angle), np.sin(angle)
    radii = _boundary_radii(design, orientation, dirs, n_march, n_bisect, t_max)
    return np.stack([radii * np.cos(angle), radii * np.sin(angle)], axis=-1)


def workspace_boundary(design: Design, orientation=(0.0, 0.0, 0.0), *, n_theta: int = 37,
                       n_phi: int = 73, n_march: int = 64, n_bisect: int = 40, t_max=None):
    """Boundary surface on a (theta, phi) grid for plotting: x, y, z arrays (n_theta, n_phi), mm."""
    theta = np.linspace(0, np.pi, n_theta)
    phi = np.linspace(0, 2 * np.pi, n_phi)
    th, ph = np.meshgrid(theta, phi, indexing="ij")
    dirs = np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], -1)
    radii = _boundary_radii(design, orientation, dirs.reshape(-1, 3), n_march, n_bisect, t_max)
    points = radii.reshape(n_theta, n_phi)[..., None] * dirs
    return points[..., 0], points[..., 1], points[..., 2]


@functools.partial(batching.jit, static_argnames=("n_march", "n_bisect"))
def _radii_jit(design, orientation, dirs, t_max, n_march, n_bisect):
    return _ray_radii(design, orientation, dirs, t_max, n_march, n_bisect)[0]


def _boundary_radii(design, orientation, dirs, n_march, n_bisect, t_max):
    orientation = jnp.asarray(orientation, dtype=jnp.float64)
    t_max = default_search_radius(design) if t_max is None else jnp.asarray(t_max, jnp.float64)
    return np.asarray(_radii_jit(design, orientation, jnp.asarray(dirs), t_max, n_march, n_bisect))
