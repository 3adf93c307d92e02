"""Load capacity: the load factor on a wrench at which the loaded mechanism loses stability, or a
hinge or strut reaches its allowable stress, whichever comes first.

The path is followed in the load factor t (the platform load t * `direction`, a wrench [N, N*mm])
with the sliders held at their inputs. At each factor: the equilibrium (`solve_forward`, from the
rigid start: one batch over a grid of factors), its stability from the lowest eigenvalue of the
tangent stiffness (`modes.modes_at`: the lowest frequency changes sign where the tangent stops
being positive definite), and the peak hinge and strut stresses against their allowables
(`design.allowable_stress`, `design.strut_allowable`). Each limit is bracketed on a grid of
`points` factors over (0, `max_factor`], then the bracket is cut by a grid of the same size
inside it, `rounds` times in all: the bracket's relative width is about (1 / points)^rounds.
The factor reported is the bracket's lower end (a load that was checked to hold).

The stability limit is either a bifurcation (the equilibrium goes on past it, unstable: a
negative lowest eigenvalue) or a limit point (no converged equilibrium past it); `Capacity.limit`
says which the bracket's upper end showed. Each factor is solved from the rigid start, without
continuation, so a "limit point" is where that solve stops converging: a snap-through (the path
turns back; (b) pushed sideways at home converges again, with `SolverConfig.max_iterations` 200,
on a far branch 2.5 x displaced beyond it) or a solve that fails short of one. It is then a
lower bound of the stability factor; the lowest frequency falling towards the bracket (as the
fourth root of the distance to a limit point) tells the two apart. Both limits are taken to be
crossed once along the path (stability lost for good, stress growing with the load): a path that
regains stability inside a grid step is not seen.

Both factors are differentiable in the design (`yield_factor`, `stability_factor`): Newton on
the critical condition (peak stress / allowable = 1; the lowest eigenvalue = 0) from a bracket's
end, the last step taken with the design live, so that its derivative is the implicit one,
-(dg / d design) / (dg / dt) at the root.

Units: loads N and N*mm, stresses MPa, the factor in multiples of `direction`.
"""

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from .. import reference
from ..beams.beam import BeamModel
from ..compliant.equilibrium import solve_forward, solve_inverse
from ..compliant.modes import modes_at
from ..core.batching import is_traced as batching_is_traced
from ..core.newton import SolverConfig
from ..core.solution import Result, describe
from ..design import Design, allowable_stress, strut_allowable


class Capacity(NamedTuple):
    """The load capacity of a mechanism held at its slider inputs (`critical_load`), batched over
    the inputs (leading shape ...).

    Attributes:
        factor: (...) the first limit's load factor (the least of the two below), in multiples
            of `direction`; NaN where neither lies within `max_factor` (NOT_BRACKETED).
        stability_factor: (...) where the tangent loses positive definiteness or the path ends;
            NaN where not within `max_factor`.
        yield_factor: (...) where the peak hinge or strut stress reaches its allowable; NaN where
            not within `max_factor`.
        governing: (...) "stability", "yield", or "none" (neither within `max_factor`).
        limit: (...) the stability limit's kind: "bifurcation" (an unstable equilibrium past it),
            "limit point" (none converged past it), "" where not bracketed.
        bracket: (..., 2, 2) the final brackets [[stability low, high], [yield low, high]].
        mode: (..., 6) the platform's motion in the lowest mode at `stability_factor` [mm, rad]
            (the mode that goes soft), NaN where not bracketed.
        stress_ratio: (..., 2) peak hinge and strut stress over their allowables at `factor`.
        result: (...) `Result` bits: NOT_BRACKETED where neither limit is within `max_factor`;
            UNSTABLE where the unloaded mechanism itself is not stable (no capacity then);
            OVER_STRESS where it is above its allowable already unloaded (`yield_factor` 0).
        evaluations: Equilibria solved in all (each probe a batch of 2 * points factors a row).
    """

    factor: np.ndarray
    stability_factor: np.ndarray
    yield_factor: np.ndarray
    governing: np.ndarray
    limit: np.ndarray
    bracket: np.ndarray
    mode: np.ndarray
    stress_ratio: np.ndarray
    result: np.ndarray
    evaluations: int


def _vector(name, value, shape_tail=(6,)):
    value = np.asarray(value, np.float64)
    if value.shape[-len(shape_tail):] != shape_tail or not np.all(np.isfinite(value)):
        raise ValueError(f"{name} must be finite with shape (..., {shape_tail[0]}), got shape "
                         f"{value.shape}")
    return value


def _probe(design, inputs, factors, direction, payload_kg, config, model):
    """At each inputs row (n, 6) and factor (n, m): (converged & stable (n, m), within the
    allowables (n, m), stress ratios (n, m, 2), lowest frequency (n, m), platform mode
    (n, m, 6), converged (n, m))."""
    n, m = factors.shape
    loads = (factors[..., None] * direction).reshape(-1, 6)
    eq = solve_forward(design, np.repeat(inputs, m, axis=0), loads, config=config, model=model)
    modes = modes_at(design, eq, payload_kg, n_modes=1)
    converged = np.asarray(eq.converged).reshape(n, m)
    lowest = np.asarray(modes.frequencies_hz)[:, 0].reshape(n, m)
    hinge = np.asarray(eq.hinge_stress).reshape(n, m, -1).max(axis=-1)
    strut = np.asarray(eq.strut_stress).reshape(n, m, -1).max(axis=-1)
    ratio = np.stack([hinge / float(allowable_stress(design)),
                      strut / float(strut_allowable(design))], axis=-1)
    stable = converged & np.isfinite(lowest) & (lowest > 0)
    within = converged & np.all(ratio <= 1.0, axis=-1)
    shapes = np.asarray(modes.platform_shapes)[:, 0].reshape(n, m, 6)
    return stable, within, ratio, lowest, shapes, converged


def _narrow(low, high, factors, holds):
    """One bracket step per row: the factors (n, k) tried inside [low, high) (n,) and whether
    the condition held at each; returns the new (low, high, crossed): high = inf while the
    condition held everywhere so far."""
    failing = ~holds
    crossed = failing.any(axis=-1)
    first = failing.argmax(axis=-1)
    rows = np.arange(len(low))
    below = np.where(first > 0, factors[rows, np.maximum(first - 1, 0)], low)
    new_low = np.where(crossed, below, factors[:, -1])
    new_high = np.where(crossed, factors[rows, first], high)
    return new_low, new_high, crossed


def critical_load(design: Design, inputs, direction, max_factor: float = 100.0,
                  points: int = 16, rounds: int = 4, payload_kg: float = 0.0,
                  config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
                  model: BeamModel = BeamModel()) -> Capacity:  # noqa: B008
    """The load factors at which the mechanism held at `inputs` (6,) or (n, 6) mm loses
    stability and reaches its allowable stress under the load t * `direction` (a wrench (6,)
    [N, N*mm]), for t in (0, `max_factor`] (see the module docstring for the method).

    Args:
        payload_kg: A point mass at the platform centre for the modes (kg); it does not change
            the stability (the tangent's sign), only the frequencies.
        points, rounds: The grid and its refinements (relative bracket width (1/points)^rounds).

    Raises:
        ValueError: for a direction of zero length or not finite, non-finite inputs, a
            non-positive `max_factor`, fewer than 2 `points` or fewer than 1 `rounds`.
    """
    direction = _vector("direction", direction)
    if direction.shape != (6,) or not np.linalg.norm(direction) > 0:
        raise ValueError(f"direction must be a nonzero wrench (6,) [N, N*mm], got {direction}")
    inputs = _vector("inputs", inputs)
    lead = inputs.shape[:-1]
    inputs = inputs.reshape(-1, 6)
    if not (np.isfinite(max_factor) and max_factor > 0):
        raise ValueError(f"max_factor must be positive and finite, got {max_factor}")
    if not (isinstance(points, int) and points >= 2 and isinstance(rounds, int) and rounds >= 1):
        raise ValueError(f"points must be an int >= 2 and rounds an int >= 1, got {points}, "
                         f"{rounds}")
    n = len(inputs)

    def probe(factors):
        # every probe padded to 2 * points factors a row (its last repeated): one batch size,
        # one compiled program for each solve
        k = factors.shape[1]
        padded = np.concatenate([factors, np.repeat(factors[:, -1:], 2 * points - k, axis=1)],
                                axis=1)
        out = _probe(design, inputs, padded, direction, payload_kg, config, model)
        return tuple(o[:, :k] for o in out)

    grid = np.broadcast_to(np.linspace(0.0, max_factor, points + 1), (n, points + 1))
    stable, within, _, _, _, converged = probe(grid)
    unstable_at_rest, over_at_rest = ~stable[:, 0], converged[:, 0] & ~within[:, 0]
    low, high = np.zeros((n, 2)), np.full((n, 2), np.inf)
    kind = np.full(n, "", dtype=object)
    evaluations = 2 * points * n
    grid = grid[:, 1:]
    tries = (grid, grid)
    for r in range(rounds):
        if r:
            both = np.concatenate(tries, axis=1)
            stable, within, _, _, _, converged = probe(both)
            evaluations += 2 * points * n
        else:
            stable, within, converged = stable[:, 1:], within[:, 1:], converged[:, 1:]
        width = tries[0].shape[1]
        held = (stable, within) if r == 0 else (stable[:, :width], within[:, width:])
        for j in range(2):
            if r and not np.any(np.isfinite(high[:, j])):
                continue
            open_ = np.isfinite(high[:, j]) if r else np.ones(n, bool)
            new_low, new_high, crossed = _narrow(low[:, j], high[:, j], tries[j], held[j])
            low[:, j] = np.where(open_, new_low, low[:, j])
            high[:, j] = np.where(open_, new_high, high[:, j])
            if j == 0:
                first = (~held[0]).argmax(axis=-1)
                past = converged[np.arange(n), first]
                kind = np.where(open_ & crossed, np.where(past, "bifurcation", "limit point"),
                                kind)
        # the next round's factors: points - 1 inside each open bracket (a closed one repeats
        # its low end: solved again, unused)
        steps = np.arange(1, points) / points
        tries = tuple(np.where(np.isfinite(high[:, j])[:, None], low[:, j, None]
                               + np.where(np.isfinite(high[:, j]), high[:, j] - low[:, j], 0.0)
                               [:, None] * steps, low[:, j, None]) for j in range(2))
    found = np.isfinite(high) & ~unstable_at_rest[:, None]
    found[:, 1] |= over_at_rest
    stability = np.where(found[:, 0], low[:, 0], np.nan)
    yielding = np.where(over_at_rest, 0.0, np.where(found[:, 1], low[:, 1], np.nan))
    none = ~found.any(axis=1)
    factor = np.where(none, np.nan, np.fmin(stability, yielding))
    governing = np.where(none, "none", np.where(found[:, 0] & ~(yielding < stability),
                                                "stability", "yield"))
    _, _, ratio, _, shapes, _ = probe(np.stack([np.where(none, 0.0, factor),
                                                np.where(found[:, 0], stability, 0.0)], axis=1))
    evaluations += 2 * points * n
    mode = np.where(found[:, 0, None], shapes[:, 1], np.nan)
    result = (np.where(none, int(Result.NOT_BRACKETED), 0)
              | np.where(unstable_at_rest, int(Result.UNSTABLE), 0)
              | np.where(over_at_rest, int(Result.OVER_STRESS), 0)).astype(np.int64)
    kind = np.where(found[:, 0], kind, "")

    def shaped(a, tail=()):
        return np.asarray(a).reshape(lead + tail)

    return Capacity(shaped(factor), shaped(stability), shaped(yielding), shaped(governing),
                    shaped(kind), shaped(np.stack([low, high], axis=-1), (2, 2)),
                    shaped(mode, (6,)), shaped(ratio[:, 0], (2,)), shaped(result), evaluations)


class PayloadCapacity(NamedTuple):
    """The least load capacity over a set of poses (`payload_capacity`).

    Attributes:
        factor: The least first-limit factor over the poses (multiples of `direction`); 0 where
            a pose is not stable unloaded (UNSTABLE in its `per_pose.result`); NaN where no pose
            has a limit within `max_factor` (each is above it then).
        index: The pose where it is least (-1 where none is bracketed).
        pose: (6,) that pose [mm, rad] (NaN where none).
        governing: "stability", "yield" or "none" at that pose.
        per_pose: `Capacity` of every pose (leading shape (n,)).
    """

    factor: float
    index: int
    pose: np.ndarray
    governing: str
    per_pose: Capacity


def payload_capacity(design: Design, poses, direction=None, max_factor: float = 100.0,
                     points: int = 16, rounds: int = 4, payload_kg: float = 0.0,
                     config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
                     model: BeamModel = BeamModel()) -> PayloadCapacity:  # noqa: B008
    """How many times `direction` (default the paper's payload, 27 N along -z:
    `reference.paper_load`) the stage carries at the poses (n, 6) [mm, rad], and where the
    least: at each pose the sliders are held at the compliant inverse's inputs that put the
    platform there under one `direction` (the stage positioned, carrying its payload), then the
    load grows (`critical_load`).

    Raises:
        ValueError: for a direction of zero length, for a pose whose inverse does not converge
            or whose inputs lie beyond the strokes (naming the first by its index), and as
            `critical_load` does.
    """
    direction = reference.paper_load() if direction is None else _vector("direction", direction)
    if direction.shape != (6,) or not np.linalg.norm(direction) > 0:
        raise ValueError(f"direction must be a nonzero wrench (6,) [N, N*mm], got {direction}")
    poses = _vector("poses", poses).reshape(-1, 6)
    eq = solve_inverse(design, poses, direction, config=config, model=model)
    beyond = int(Result.OUTSIDE_STROKE | Result.UNREACHABLE)
    bad = ~np.asarray(eq.converged) | (np.asarray(eq.result) & beyond != 0)
    if np.any(bad):
        k = int(np.flatnonzero(bad)[0])
        why = describe(int(np.asarray(eq.result)[k]))
        raise ValueError(f"pose {k} ({poses[k].tolist()}): {why} (the stage cannot be positioned "
                         f"there under the load)")
    cap = critical_load(design, np.asarray(eq.inputs), direction, max_factor, points, rounds,
                        payload_kg, config, model)
    unstable = np.flatnonzero(np.asarray(cap.result) & int(Result.UNSTABLE))
    if len(unstable):            # a pose not stable even unloaded: no capacity there
        k = int(unstable[0])
        return PayloadCapacity(0.0, k, poses[k], "stability", cap)
    if np.all(np.isnan(cap.factor)):
        return PayloadCapacity(float("nan"), -1, np.full(6, np.nan), "none", cap)
    k = int(np.nanargmin(cap.factor))
    return PayloadCapacity(float(cap.factor[k]), k, poses[k], str(cap.governing[k]), cap)


def _stress_ratio(design, inputs, t, direction, config, model):
    """The peak hinge or strut stress over its allowable at the load factor t (and whether the
    solve converged)."""
    eq = solve_forward(design, inputs, t * direction, config=config, model=model)
    ratio = jnp.maximum(jnp.max(eq.hinge_stress) / allowable_stress(design),
                        jnp.max(eq.strut_stress) / strut_allowable(design))
    return ratio, jnp.all(eq.converged)


def _implicit_root(condition, design, start, iterations):
    """The load factor t where condition(design, t) = (g, converged) has g = 0: `iterations`
    Newton steps from `start` with the design held (values only), then one with it live, whose
    derivative at the root is the implicit one, -(dg / d design) / (dg / dt). Returns (t,
    converged): every solve converged and the last held step moved t by under 1e-9 of it."""
    frozen = jax.lax.stop_gradient(design)

    def value_and_slope(t):
        (g, ok), (slope, _) = jax.jvp(lambda tt: condition(frozen, tt), (t,), (jnp.ones_like(t),))
        return g, slope, ok

    t = jnp.asarray(start, jnp.float64)
    ok = jnp.asarray(True)
    step = jnp.asarray(jnp.inf)
    for _ in range(iterations):
        g, slope, ok_k = value_and_slope(t)
        step = g / slope
        t, ok = t - step, ok & ok_k
    t = jax.lax.stop_gradient(t)
    g, ok_k = condition(design, t)
    _, slope, _ = value_and_slope(t)
    converged = ok & ok_k & (jnp.abs(step) <= 1e-9 * jnp.abs(t))
    return t - g / jax.lax.stop_gradient(slope), converged


def _check_root_input(direction, start):
    direction = jnp.asarray(direction, jnp.float64)
    if not batching_is_traced(direction) and not float(jnp.linalg.norm(direction)) > 0:
        raise ValueError("direction must be a nonzero wrench (6,) [N, N*mm]")
    if not batching_is_traced(start) and not float(start) > 0:
        raise ValueError(f"start must be a positive load factor, got {start}")
    return direction


def yield_factor(design: Design, inputs, direction, start, iterations: int = 6,
                 config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
                 model: BeamModel = BeamModel()):  # noqa: B008
    """The load factor t (multiples of the wrench `direction` [N, N*mm]) at which the peak hinge
    or strut stress of the mechanism held at `inputs` (6,) mm reaches its allowable,
    differentiable in the design (jax.grad, jvp): Newton on the stress ratio from `start` (e.g.
    `critical_load`'s yield bracket), the last step with the design live (`_implicit_root`).
    Returns (t, converged).

    Raises:
        ValueError: for a zero direction, or a non-positive `start` (concrete values).
    """
    direction = _check_root_input(direction, start)
    inputs = jnp.asarray(inputs, jnp.float64)

    def condition(d, t):
        ratio, ok = _stress_ratio(d, inputs, t, direction, config, model)
        return ratio - 1.0, ok

    return _implicit_root(condition, design, start, iterations)


def stability_factor(design: Design, inputs, direction, start, iterations: int = 8,
                     payload_kg: float = 0.0,
                     config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
                     model: BeamModel = BeamModel()):  # noqa: B008
    """The load factor t at which the loaded tangent's lowest eigenvalue reaches zero (a
    bifurcation: the equilibrium goes on past it), differentiable in the design through that
    eigenvalue: Newton on f_1 |f_1| (the lowest frequency, signed: the eigenvalue over
    (2 pi)^2 and the mode's mass, whose zero the mass does not move) from `start` (e.g.
    `critical_load`'s stability bracket), the last step with the design live. At a limit point
    no equilibrium converges past it: converged is False there. Returns (t, converged).

    Raises:
        ValueError: for a zero direction, or a non-positive `start` (concrete values).
    """
    direction = _check_root_input(direction, start)
    inputs = jnp.asarray(inputs, jnp.float64)

    def condition(d, t):
        eq = solve_forward(d, inputs, t * direction, config=config, model=model)
        m = modes_at(d, eq, payload_kg, n_modes=1)
        f = m.frequencies_hz[0]
        return f * jnp.abs(f), eq.converged & m.converged

    return _implicit_root(condition, design, start, iterations)
