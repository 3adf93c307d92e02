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

from ..core import batching, implicit
from ..core.units import DEG
from ..design import Design
from ..kinematics import ik_one, rigid_ik, within_stroke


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


def random_poses(design: Design, n: int, rng, max_translation=2.0, max_rotation=2.0 * DEG,
                 batch: int | None = None) -> np.ndarray:
    """n random reachable poses: uniform in a box about home, kept where every limb's rigid IK is
    real and every slider input lies within the strokes (rejection).

    Candidates are drawn `batch` at a time (the batch's translations, then its rotations) and the
    accepted ones kept in the order drawn, so a seed gives the same poses on every machine.

    Args:
        design: The mechanism (its strokes, mm).
        n: Number of poses.
        rng: A `numpy.random.Generator` (advanced in place) or an integer seed.
        max_translation: x, y, z uniform in +-max_translation, mm from home.
        max_rotation: rx, ry, rz uniform in +-max_rotation, rad.
        batch: Candidates per draw (default 4 n).

    Returns:
        numpy array of shape `(n, 6)`: [x, y, z in mm from home, rx, ry, rz in rad].
    """
    rng = np.random.default_rng(rng)   # a Generator is returned unchanged
    batch = 4 * n if batch is None else batch
    found, count, drawn = [], 0, 0
    while count < n:
        if drawn >= 1000 * max(n, batch):
            raise ValueError(f"{count} of {drawn} candidate poses reachable: the box (+-"
                             f"{max_translation} mm, +-{max_rotation} rad) misses the workspace")
        poses = np.concatenate([rng.uniform(-max_translation, max_translation, (batch, 3)),
                                rng.uniform(-max_rotation, max_rotation, (batch, 3))], axis=1)
        inputs, real = rigid_ik(design, poses)
        ok = np.all(np.asarray(real) & np.asarray(within_stroke(design, inputs)), axis=1)
        found.append(poses[ok])
        count += int(ok.sum())
        drawn += batch
    return np.concatenate(found)[:n]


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


class StressLimitedWorkspace(NamedTuple):
    """The constant-orientation workspace under a platform load, limited by the hinge stress.

    Along each ray from home the boundary is the first of: a stroke limit or the loss of a real
    rigid-IK solution (the kinematic exit, as `workspace`), or the point where the peak hinge von
    Mises stress of the loaded, compliant inverse solve reaches `allowable`.

    Attributes:
        volume: Volume in mm^3 (the quadrature of `workspace` on the stress-limited radii).
        kinematic_volume: Volume of the kinematic workspace on the same rays, mm^3.
        radii: (n,) stress-limited distance from home to the boundary along each ray, mm.
        kinematic_radii: (n,) kinematic exit along each ray, mm.
        stress_limited: (n,) True where the stress, not the kinematics, ends the ray.
        home_stress: Peak hinge von Mises stress at home under the load, MPa (the workspace is
            empty, volume 0, when it is above `allowable`).
        boundary_stress: (n,) peak hinge stress at the returned boundary point (interpolated
            between the bracketing solves), MPa.
        converged: True when every compliant solve it used converged.
        result: Combined result code (`solution.Result`) of those solves' solver bits, and
            NONFINITE where a kinematic ray was unbounded.
        directions: (n, 3) unit ray directions.
        weights: (n,) solid-angle quadrature weights, sr (sum 4 pi).
    """

    volume: jax.Array
    kinematic_volume: jax.Array
    radii: jax.Array
    kinematic_radii: jax.Array
    stress_limited: jax.Array
    home_stress: jax.Array
    boundary_stress: jax.Array
    converged: jax.Array
    result: jax.Array
    directions: jax.Array
    weights: jax.Array


_SOLVER_BITS = 1 | 2 | 4   # Result.MAX_ITERATIONS | NONFINITE | LINE_SEARCH_STALLED


def _any_bits(codes):
    """The bitwise or of an integer array's entries."""
    bits = jnp.left_shift(jnp.ones((), codes.dtype), jnp.arange(8, dtype=codes.dtype))
    present = jnp.any((jnp.reshape(codes, (-1, 1)) & bits[None, :]) != 0, axis=0)
    return jnp.sum(jnp.where(present, bits, 0)).astype(codes.dtype)


def _peak_hinge_stress(design, poses, load, config, model):
    """Peak hinge stress (MPa) of the loaded inverse solve at each pose (inf where it failed),
    whether it converged, and its solver result bits."""
    from ..compliant.equilibrium import solve_inverse

    eq = solve_inverse(design, poses, load, config=config, model=model)
    peak = jnp.max(eq.hinge_stress, axis=(-2, -1))
    return jnp.where(eq.converged, peak, jnp.inf), eq.converged, eq.result & _SOLVER_BITS


def stress_limited_workspace(design: Design, load, allowable, orientation=(0.0, 0.0, 0.0), *,
                             n_theta: int = 12, n_phi: int = 24, n_samples: int = 12,
                             n_refine: int = 3, n_march: int = 64, n_bisect: int = 40,
                             t_max=None, config=None, model=None) -> StressLimitedWorkspace:
    """The workspace under `load` in which every hinge stays at or below `allowable`.

    Each ray's kinematic exit t_k is found as in `workspace`. The loaded inverse problem
    (`equilibrium.solve_inverse`) is solved at home and at `n_samples` evenly spaced points of
    [0, t_k] (values only); the first sample above `allowable` brackets the stress limit, which
    `n_refine` steps of regula falsi (values only) narrow. The boundary is the linear
    interpolation of the stress between the bracket's ends, where the solves are repeated with
    derivatives: the volume is differentiable in the design (through the stresses and t_k), a
    smooth function between the points where a bracket moves. Use few rays and samples in an
    optimisation loop and many for reporting (the experiments state how well they agree).

    Args:
        design: The mechanism.
        load: Platform wrench [Fx, Fy, Fz in N, Mx, My, Mz in N*mm] (6,).
        allowable: Allowable peak hinge von Mises stress, MPa.
        orientation: Fixed platform angles [rx, ry, rz], rad.
        n_theta, n_phi: Ray quadrature (as `workspace`).
        n_samples: Stress samples per ray (solves per ray before refinement).
        n_refine: Regula-falsi steps on each bracket (one solve per ray each).
        n_march, n_bisect, t_max: The kinematic exit's search (as `workspace`).
        config, model: `newton.SolverConfig` and `beam.BeamModel` of the solves (defaults).

    Returns:
        StressLimitedWorkspace (volumes mm^3, radii mm, stresses MPa, solver status).
    """
    from ..beams.beam import BeamModel
    from ..core.newton import SolverConfig

    orientation = jnp.asarray(orientation, dtype=jnp.float64)
    if orientation.shape != (3,):
        raise ValueError(f"orientation must be [rx, ry, rz] in rad, got shape {orientation.shape}")
    load = jnp.asarray(load, dtype=jnp.float64)
    if load.shape != (6,):
        raise ValueError(f"load must be a wrench [Fx, Fy, Fz N, Mx, My, Mz N*mm], got shape "
                         f"{load.shape}")
    if not batching.is_traced(allowable) and not float(allowable) > 0:
        raise ValueError(f"allowable must be a positive stress in MPa, got {allowable}")
    for name, n in (("n_samples", n_samples), ("n_refine", n_refine)):
        if not isinstance(n, int) or n < (1 if name == "n_samples" else 0):
            raise ValueError(f"{name} must be an int >= {1 if name == 'n_samples' else 0}, "
                             f"got {n!r}")
    t_max = default_search_radius(design) if t_max is None else jnp.asarray(t_max, jnp.float64)
    return _stress_limited(design, load, jnp.asarray(allowable, jnp.float64), orientation, t_max,
                           n_theta, n_phi, n_samples, n_refine, n_march, n_bisect,
                           config or SolverConfig(), model or BeamModel())


@functools.partial(batching.jit, static_argnames=("n_theta", "n_phi", "n_samples", "n_refine",
                                                  "n_march", "n_bisect", "config", "model"))
def _stress_limited(design, load, allowable, orientation, t_max, n_theta, n_phi, n_samples,
                    n_refine, n_march, n_bisect, config, model):
    dirs_np, weights_np = sphere_quadrature(n_theta, n_phi)
    dirs, weights = jnp.asarray(dirs_np), jnp.asarray(weights_np)
    radii, t_kin, limited, home_stress, boundary, converged, result = _stress_limited_rays(
        design, load, allowable, orientation, t_max, dirs, n_samples, n_refine, n_march,
        n_bisect, config, model)
    volume = jnp.sum(weights * radii**3) / 3.0
    kinematic = jnp.sum(weights * t_kin**3) / 3.0
    return StressLimitedWorkspace(volume, kinematic, radii, t_kin, limited, home_stress,
                                  boundary, converged, result, dirs, weights)


def _stress_limited_rays(design, load, allowable, orientation, t_max, dirs, n_samples, n_refine,
                         n_march, n_bisect, config, model):
    """The stress-limited boundary along each of the unit `dirs` (n, 3) (the method of
    `stress_limited_workspace`): (radii, kinematic radii, stress-limited, home stress, boundary
    stress, converged, result)."""
    n = dirs.shape[0]
    t_kin, found = _ray_radii(design, orientation, dirs, t_max, n_march, n_bisect)
    home_ok = is_feasible(design, jnp.zeros(3), orientation)
    t_kin = jnp.where(home_ok, t_kin, 0.0)

    def poses(fractions, t):                       # fractions (n, m) of t (n,) -> (n * m, 6)
        points = (fractions * t[:, None])[..., None] * dirs[:, None, :]
        rot = jnp.broadcast_to(orientation, points.shape)
        return jnp.concatenate([points, rot], axis=-1).reshape(-1, 6)

    fixed = jax.lax.stop_gradient((design, t_kin))
    stress = functools.partial(_peak_hinge_stress, load=load, config=config, model=model)
    grid = jnp.broadcast_to(jnp.arange(n_samples + 1) / n_samples, (n, n_samples + 1))
    sampled, ok, bits = stress(fixed[0], poses(grid, fixed[1]))
    sampled = sampled.reshape(n, n_samples + 1)
    over = sampled > allowable
    limited = jnp.any(over[:, 1:], axis=1)
    first = jnp.argmax(over[:, 1:], axis=1) + 1    # first sample above; meaningful if limited
    f_lo = jnp.where(limited, (first - 1) / n_samples, 1.0)
    f_hi = jnp.where(limited, first / n_samples, 1.0)
    s_lo = jnp.take_along_axis(sampled, (first - 1)[:, None], axis=1)[:, 0]
    s_hi = jnp.take_along_axis(sampled, first[:, None], axis=1)[:, 0]

    def refine(_, carry):
        f_lo, f_hi, s_lo, s_hi, ok, bits = carry
        w = jnp.where(jnp.isfinite(s_hi), (allowable - s_lo) / (s_hi - s_lo), 0.5)
        f_mid = f_lo + jnp.clip(w, 0.1, 0.9) * (f_hi - f_lo)   # safeguarded regula falsi
        s_mid, ok_mid, bits_mid = stress(fixed[0], poses(f_mid[:, None], fixed[1]))
        up = s_mid > allowable
        return (jnp.where(up, f_lo, f_mid), jnp.where(up, f_mid, f_hi),
                jnp.where(up, s_lo, s_mid), jnp.where(up, s_mid, s_hi),
                ok & jnp.all(ok_mid | ~limited), bits | _any_bits(jnp.where(limited, bits_mid, 0)))

    carry = (f_lo, f_hi, s_lo, s_hi, jnp.all(ok), _any_bits(bits))
    f_lo, f_hi, _, _, ok_all, bits_all = jax.lax.fori_loop(0, n_refine, refine, carry)
    f_lo, f_hi = jax.lax.stop_gradient((f_lo, f_hi))
    # The bracket's ends again, with derivatives (design, and t_k through the poses).
    ends, ok_ends, bits_ends = stress(design, poses(jnp.stack([f_lo, f_hi], 1), t_kin))
    ends = ends.reshape(n, 2)
    finite = jnp.all(jnp.isfinite(ends), axis=1)
    usable = finite & limited & (ends[:, 1] > ends[:, 0])
    safe = jnp.where(usable[:, None], ends, jnp.array([[0.0, 1.0]]))   # no 0/0 in derivatives
    w = jnp.clip((allowable - safe[:, 0]) / (safe[:, 1] - safe[:, 0]), 0.0, 1.0)
    fraction = jnp.where(limited, f_lo + w * (f_hi - f_lo), 1.0)
    home_stress = sampled[0, 0]
    radii = jnp.where(home_stress > allowable, 0.0, fraction * t_kin)
    boundary = jnp.where(limited, allowable, ends[:, 1])
    converged = ok_all & jnp.all(ok_ends) & jnp.all(finite | ~limited)
    result = bits_all | _any_bits(bits_ends) | jnp.where(jnp.all(found), 0, 2)
    return radii, t_kin, limited, home_stress, boundary, converged, result


def stress_limited_radii(design: Design, load, allowable, directions, orientation=(0.0, 0.0, 0.0),
                         *, n_samples: int = 12, n_refine: int = 3, n_march: int = 64,
                         n_bisect: int = 40, t_max=None, config=None, model=None):
    """The stress-limited boundary of `stress_limited_workspace` along any unit directions
    (n, 3): the region's radius R(d) between the quadrature's rays (a claimed workspace is the
    star-shaped set {t d : 0 <= t <= R(d)}). Differentiable in the design as the volume is.
    Traceable (no compile of its own: call it inside a jitted function or on concrete arrays).

    Returns:
        (radii (n,) mm, stress_limited (n,), converged (scalar), result (scalar)).
    """
    from ..beams.beam import BeamModel
    from ..core.newton import SolverConfig

    directions = jnp.asarray(directions, jnp.float64)
    if directions.ndim != 2 or directions.shape[-1] != 3:
        raise ValueError(f"directions must be (n, 3) unit vectors, got shape {directions.shape}")
    t_max = default_search_radius(design) if t_max is None else jnp.asarray(t_max, jnp.float64)
    radii, _, limited, _, _, converged, result = _stress_limited_rays(
        design, jnp.asarray(load, jnp.float64), jnp.asarray(allowable, jnp.float64),
        jnp.asarray(orientation, jnp.float64), t_max, directions, n_samples, n_refine, n_march,
        n_bisect, config or SolverConfig(), model or BeamModel())
    return radii, limited, converged, result
