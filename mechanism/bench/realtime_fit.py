"""The fit of a corrected inverse (`realtime.fit`, which returns a `realtime.CorrectedIK`): the
region's box, the sampled compliant solves, the least-squares polynomials per cell (reweighted
toward the least max error), the choice of basis. Lengths in mm, angles in rad."""

import dataclasses
import itertools
import time
from typing import NamedTuple

import numpy as np

from .. import geometry, reference
from ..beams.beam import BeamModel
from ..compliant import equilibrium
from ..core.newton import SolverConfig
from ..core.solution import Result, describe
from ..design import Design
from .realtime_eval import (
    cell_of,
    chebyshev_basis,
    inputs_at,
    polynomial,
    prepared,
    rigid_inputs,
    status_of,
    unit_lines,
)


_NAMES = ("x", "y", "z", "rx", "ry", "rz")


@dataclasses.dataclass(frozen=True)
class Region:
    """Where a fit holds: every rigid-IK input within [stroke_min, stroke_max] (mm; None: the
    design's), |rx|, |ry|, |rz| <= max_rotation (rad, scalar or (3,)) and, where given,
    |x|, |y|, |z| <= max_translation (mm, scalar or (3,))."""

    max_rotation: object = float(np.radians(1.0))
    max_translation: object = None
    stroke_min: float | None = None
    stroke_max: float | None = None


def _rigid_geometry(design: Design) -> dict:
    """The rigid geometry the evaluator needs, numpy float64: base points B_i (6, 3) mm (slider
    ends at zero input, as built), slider directions a_i (6, 3), platform points M_i (6, 3) mm,
    home height z0 mm, the six limb lengths (6,) mm (as built)."""
    return {"base": np.asarray(geometry.base_points(design), np.float64),
            "directions": np.asarray(geometry.slider_directions(design), np.float64),
            "platform": np.asarray(geometry.platform_points(design), np.float64),
            "home_height": float(geometry.home_height(design)),
            "lengths": np.array(np.broadcast_to(np.asarray(geometry.limb_lengths(design),
                                                           np.float64), (6,)))}


class Basis(NamedTuple):
    """A polynomial space for W: translation degree <= `translation`, rotation degree <=
    `rotation`, total <= `total`, on `cells` x `cells` x `cells` cells of the translation box
    (one polynomial per cell, no continuity imposed). `caps`, where given, lowers the
    translation degree further per rotation degree: caps[k] for the rotation parts of degree k."""

    cells: int
    translation: int
    rotation: int
    total: int
    caps: tuple = ()


BASES = (Basis(2, 4, 4, 5), Basis(2, 5, 4, 5), Basis(2, 5, 4, 6, (5, 5, 4, 3, 1)),
         Basis(2, 5, 4, 6), Basis(2, 6, 4, 6), Basis(2, 6, 4, 7), Basis(2, 7, 4, 7))
"""`fit`'s default candidates, cheapest first (420, 441, 694, 784, 812, 1322, 1358 terms a
cell). Rotation degree 3 stalls at 20-30 nm whatever the translation degree; at rotation degree
4 the translation degree of the degree-4 rotation parts can drop to 1 (694 terms, 4.9 nm max
on 15 000 held-out poses of the paper's (a), plain least squares) where dropping it to 0 or the
degree-3 parts' to 2 costs 13 / 7.4 nm. The measurements: experiments/README.md, realtime_ik."""


def _graded(degree: int) -> list:
    """3-multi-indices of degree <= degree, by degree then lexicographic: each one's parent (its
    last nonzero power lowered by one) comes before it."""
    parts = [k for k in itertools.product(range(degree + 1), repeat=3) if sum(k) <= degree]
    return sorted(parts, key=lambda k: (sum(k), k))


def _exponents(basis: Basis) -> np.ndarray:
    """Multi-indices (terms, 6) of a `Basis`: rotation parts r in graded order, each followed by
    the graded translation parts t with |t| <= min(translation, total - |r|), a prefix of the
    first's (so that a term's values are one rotation value times a contiguous run)."""
    rotation = [r for r in _graded(min(basis.rotation, basis.total))]
    translation = _graded(basis.translation)
    caps = tuple(basis.caps) + (basis.translation,) * (basis.rotation + 1)
    terms = [t + r for r in rotation for t in translation
             if sum(t) <= min(basis.total - sum(r), caps[sum(r)])]
    return np.array(terms, np.int64).reshape(-1, 6)


def _region_arrays(design: Design, region: Region) -> dict:
    rot = np.broadcast_to(np.asarray(region.max_rotation, np.float64), (3,)).copy()
    smin = float(design.stroke_min if region.stroke_min is None else region.stroke_min)
    smax = float(design.stroke_max if region.stroke_max is None else region.stroke_max)
    if not (np.all(rot >= 0) and np.all(np.isfinite(rot))):
        raise ValueError(f"region.max_rotation must be finite and >= 0 rad, got {rot}")
    if not smin < smax:
        raise ValueError(f"region strokes: stroke_min ({smin} mm) must be below stroke_max "
                         f"({smax} mm)")
    arrays = dict(_rigid_geometry(design), max_rotation=rot, stroke_min=smin, stroke_max=smax,
                  moment_scale=float(design.platform_radius))
    return arrays


def _draw(arrays, rng, n, half):
    """n candidate poses uniform in the box +-half (3,) mm, +-max_rotation."""
    return np.concatenate([rng.uniform(-half, half, (n, 3)),
                           rng.uniform(-arrays["max_rotation"], arrays["max_rotation"], (n, 3))],
                          axis=1)


def _inside_strokes(arrays, poses):
    rigid, real = rigid_inputs(arrays, poses)[:2]
    return np.all(real & (rigid >= arrays["stroke_min"]) & (rigid <= arrays["stroke_max"]),
                  axis=1)


def _fitted_box(arrays, region, rng, candidates=200_000):
    """The box (lower, upper (6,)) around the region's translations: rigid IK on random
    candidates in a box grown until the region lies well inside it, their extremes pushed to the
    region's boundary (`_extremes`), padded by 1 % of the span."""
    limit = None if region.max_translation is None else \
        np.broadcast_to(np.asarray(region.max_translation, np.float64), (3,))
    half = np.full(3, 2.0 * (arrays["stroke_max"] - arrays["stroke_min"]))
    if limit is not None:
        half = np.minimum(half, limit)
    for _ in range(6):
        poses = _draw(arrays, rng, candidates, half)
        inside = poses[_inside_strokes(arrays, poses)]
        if len(inside) < 100:
            raise ValueError(f"the region is empty or nearly so: {len(inside)} of {candidates} "
                             f"candidate poses within +-{half} mm have every rigid input within "
                             f"[{arrays['stroke_min']}, {arrays['stroke_max']}] mm")
        extent = np.max(np.abs(inside[:, :3]), axis=0)
        grow = extent > 0.9 * half
        if limit is not None:
            grow &= half < limit
        if not np.any(grow):
            break
        half = np.where(grow, 2.0 * half, half) if limit is None else \
            np.where(grow, np.minimum(2.0 * half, limit), half)
    lo, hi = _extremes(arrays, inside, rng, limit)
    pad = 0.01 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    if limit is not None:
        lo, hi = np.maximum(lo, -limit), np.minimum(hi, limit)
    lower = np.concatenate([lo, -arrays["max_rotation"]])
    upper = np.concatenate([hi, arrays["max_rotation"]])
    if np.any(upper <= lower):
        flat = [_NAMES[k] for k in np.flatnonzero(upper <= lower)]
        raise ValueError(f"the region has no extent in {flat}")
    return lower, upper


def _push(arrays, poses, axis, sign, reach, steps=40):
    """Each pose (m, 6) moved along +-axis as far as the region allows (bisection on the
    distance, in [0, reach] mm): the moved poses."""
    low, high = np.zeros(len(poses)), np.full(len(poses), float(reach))
    unit = np.zeros(6)
    unit[axis] = sign
    for _ in range(steps):
        mid = 0.5 * (low + high)
        inside = _inside_strokes(arrays, poses + mid[:, None] * unit)
        low, high = np.where(inside, mid, low), np.where(inside, high, mid)
    return poses + low[:, None] * unit


def _extremes(arrays, inside, rng, limit, starts=32, rounds=60):
    """The region's translation extremes (lower, upper (3,) mm): from the `starts` most extreme
    of the samples `inside` along each axis and sign, pushed to the boundary along that axis,
    then improved by random moves of the other coordinates (shrinking; a move kept where the
    push from it reaches further): a stochastic ascent of each extreme, which sampling alone
    misses where the region thins out (measured on (b), rotations <= 1 deg: z up to 4.17 mm
    from 200 000 candidates, 4.49 mm from 2e7, 4.59 mm so; y 5.29, 5.92, 6.15 mm). Bounded by
    `limit` where given."""
    lower, upper = np.empty(3), np.empty(3)
    rot = arrays["max_rotation"]
    for axis in range(3):
        reach = 4.0 * float(np.ptp(inside[:, axis])) + 1.0
        for sign, out in ((1.0, upper), (-1.0, lower)):
            order = np.argsort(-sign * inside[:, axis])[:starts]
            best = _push(arrays, inside[order], axis, sign, reach)
            step = np.r_[np.full(3, 0.05 * float(np.ptp(inside[:, axis]))), rot]
            for k in range(rounds):
                trial = best + rng.normal(0.0, 1.0, best.shape) * step * (1.0 - k / rounds)
                trial[:, axis] = best[:, axis]
                trial[:, 3:] = np.clip(trial[:, 3:], -rot, rot)
                ok = _inside_strokes(arrays, trial)
                moved = _push(arrays, np.where(ok[:, None], trial, best), axis, sign, reach)
                better = ok & (sign * moved[:, axis] > sign * best[:, axis])
                best = np.where(better[:, None], moved, best)
            out[axis] = float(np.max(sign * best[:, axis]) * sign)
    if limit is not None:
        lower, upper = np.maximum(lower, -limit), np.minimum(upper, limit)
    return lower, upper


def sample_region(cik_or_arrays, n: int, rng, rotations: str = "uniform") -> np.ndarray:
    """n poses (n, 6) [mm, rad] in a fit's region (rejection from its box): uniform, or with
    `rotations="chebyshev"` each angle drawn from the arcsine density of the Chebyshev points,
    max_rotation cos(pi u) (the fit's samples: they weight the rotation box's faces, where a
    polynomial's error peaks; on the paper's (a) at 694 terms 4.3 nm max over 30 000 uniform
    held-out poses against 6.4 nm from uniform samples)."""
    if rotations not in ("uniform", "chebyshev"):
        raise ValueError(f"rotations must be 'uniform' or 'chebyshev', got {rotations!r}")
    arrays = getattr(cik_or_arrays, "arrays", cik_or_arrays)      # a CorrectedIK or its arrays
    rng = np.random.default_rng(rng)
    found, count = [], 0
    for _ in range(10_000):
        poses = rng.uniform(arrays["lower"], arrays["upper"], (max(4 * n, 1000), 6))
        if rotations == "chebyshev":
            poses[:, 3:] = arrays["max_rotation"] * np.cos(np.pi * rng.uniform(size=(len(poses),
                                                                                     3)))
        poses = poses[status_of(arrays, poses) == 0]
        found.append(poses)
        count += len(poses)
        if count >= n:
            return np.concatenate(found)[:n]
    raise ValueError(f"only {count} poses found in the region")


def _targets(arrays, poses, inputs):
    """W = G^T dL (n, 6) mm for poses and their compliant inputs (n, 6) mm."""
    rigid, _, points, centre, *_ = rigid_inputs(arrays, poses)
    ends = arrays["base"] + inputs[..., None] * arrays["directions"]
    change = np.sqrt(np.sum((points - ends) ** 2, axis=-1)) - arrays["lengths"]
    lines = unit_lines(arrays, rigid, points, centre)
    return np.einsum("nij,ni->nj", lines, change)


def _solve(design, poses, load, config, model, chunk=4096):
    """Compliant inverse inputs (n, 6) mm; ValueError where a solve fails."""
    out = []
    for k in range(0, len(poses), chunk):
        eq = equilibrium.solve_inverse(design, poses[k:k + chunk], load, config=config,
                                       model=model)
        bad = ~np.asarray(eq.converged)
        if np.any(bad):
            result = np.asarray(eq.result)[bad]
            first = int(np.flatnonzero(bad)[0]) + k
            raise ValueError(f"solve_inverse failed at {int(bad.sum())} of the region's sampled "
                             f"poses (first: {poses[first].tolist()}, "
                             f"{describe(Result(int(result[0])))}): the fit cannot cover this "
                             f"region; narrow it (Region.max_rotation, max_translation)")
        out.append(np.asarray(eq.inputs))
    return np.concatenate(out)


def _least_squares(basis, targets):
    """Coefficients (terms, 6) by least squares through a QR of the basis (n, terms)."""
    q, r = np.linalg.qr(basis)
    return np.linalg.solve(r, q.T @ targets)


def _fit_cells(arrays, poses, targets, least, inputs=None, steps=0):
    """Per-cell coefficients (cells, 6, terms) and covered flags (cells,) (cells with samples);
    None where a covered cell has fewer than `least` samples. With `inputs` (n, 6) mm and
    `steps` > 0: that many reweighted refits toward the least max error in the inputs (Lawson's
    iteration, weights times the square root of each sample's max error: the plain update,
    weights times the error, fits the sampled edges at the cost of the poses between them)."""
    cell, x = cell_of(arrays, poses)
    count = int(np.prod(arrays["cells"]))
    coefficients = np.zeros((count, 6, len(arrays["exponents"])))
    covered = np.zeros(count, np.int64)
    for c in range(count):
        at = cell == c
        if not np.any(at):
            continue
        if at.sum() < least:
            return None
        basis, weight = chebyshev_basis(arrays, x[at]), np.ones(int(at.sum()))
        for step in range(steps + 1 if inputs is not None else 1):
            root = np.sqrt(weight)[:, None]
            coefficients[c] = _least_squares(basis * root, targets[at] * root).T
            if step < steps:
                error = np.max(np.abs(inputs_at(arrays, poses[at], basis @ coefficients[c].T)[0]
                                      - inputs[at]), axis=1)
                weight = weight * np.sqrt(error + 1e-3 * error.max())
                weight /= weight.mean()
        covered[c] = 1
    return coefficients, covered


def fit(design: Design, load=None, region: Region | None = None, bases=BASES,
        samples: int = 120_000, validation: int = 4_000, tolerance: float = 2.5e-6,
        seed: int = 0, minimax_steps: int = 5,
        config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
        model: BeamModel | None = None):
    """Fits a corrected inverse to `equilibrium.solve_inverse` over a region of the workspace.

    Args:
        design: The mechanism (its rigid geometry and strokes, mm), or a
            `calibration.Calibration`: the identified machine, with the element theory it was
            fitted with (the artifact of a calibrated machine in one call; the bench frames are
            the bench's, not the machine's, and stay out).
        load: Platform wrench [N, N*mm]; default the paper's 27 N along -z
            (`reference.paper_load`), the load it computed its corrected values for.
        region: `Region`; default every rigid input within the design's strokes, |rx|, |ry|,
            |rz| <= 1 deg.
        bases: Candidate `Basis`es, cheapest first; the first whose validation max error is
            within `tolerance` is kept, else the one with the smallest. A candidate is skipped
            where a cell holding samples holds fewer than twice its terms.
        samples, validation: Solved poses for the least squares (rotations from the Chebyshev
            density, `sample_region`) and for choosing the basis (uniform in the region).
        minimax_steps: Reweighted refits per cell toward the least max error (`_fit_cells`;
            0: plain least squares). Measured on the paper's (a) at 694 terms, 125 000
            samples: 3.0 nm max over 15 000 held-out poses after 5, 4.9 nm with none.
        tolerance: Target max error on the validation poses, mm: half the 5 nm goal, since
            the max over more poses comes out larger (paper's (a): 1.7 nm over the 4 000
            validation poses, 3.7 nm over 10 000 held-out ones).
        seed: Seed of the sampled poses.
        config, model: The solves' numerics and element theory (`solve_inverse`; default
            Timoshenko, or the calibration's).

    Returns:
        CorrectedIK; its `info` holds the basis, errors (mm) and times (s).

    Raises:
        ValueError: for an empty region, one where solve_inverse fails (names the pose), or
            too few samples for every candidate.
    """
    from .calibration import Calibration
    from .realtime import CorrectedIK

    if isinstance(design, Calibration):
        model = design.beam_model if model is None else model
        design = design.design
    model = BeamModel() if model is None else model
    region = Region() if region is None else region
    load = reference.paper_load() if load is None else np.asarray(load, np.float64)
    if load.shape != (6,) or not np.all(np.isfinite(load)):
        raise ValueError(f"load must be a finite wrench of shape (6,) [N, N*mm], got {load}")
    if samples < 1 or validation < 1:
        raise ValueError(f"samples ({samples}) and validation ({validation}) must be >= 1")
    if minimax_steps < 0:
        raise ValueError(f"minimax_steps must be >= 0, got {minimax_steps}")
    rng = np.random.default_rng(seed)
    arrays = _region_arrays(design, region)
    arrays["lower"], arrays["upper"] = _fitted_box(arrays, region, rng)
    arrays["cells"], arrays["covered"] = np.ones(3, np.int64), np.ones(1, np.int64)
    poses = np.concatenate([sample_region(arrays, samples, rng, rotations="chebyshev"),
                            sample_region(arrays, validation, rng)])
    t0 = time.perf_counter()
    inputs = _solve(design, poses, load, config, model)
    solve_time = time.perf_counter() - t0
    targets = _targets(arrays, poses, inputs)
    train, check = slice(0, samples), slice(samples, None)
    t0 = time.perf_counter()
    best, tried = None, []
    for basis in bases:
        basis = Basis(*basis)
        exponents = _exponents(basis)
        trial = dict(arrays, exponents=exponents, cells=np.full(3, basis.cells, np.int64),
                     covered=np.ones(basis.cells ** 3, np.int64))
        fitted = _fit_cells(trial, poses[train], targets[train], 2 * len(exponents),
                            inputs[train], minimax_steps)
        if fitted is None:
            tried.append({"basis": list(basis), "terms": len(exponents),
                          "skipped": "a cell with fewer samples than twice the terms"})
            continue
        trial["coefficients"], trial["covered"] = fitted
        at = poses[check]
        status = status_of(trial, at)
        inside = status == 0          # validation poses in a cell without samples: not fitted
        result = inputs_at(trial, at[inside], polynomial(trial, at[inside]))[0]
        error = float(np.max(np.abs(result - inputs[check][inside])))
        tried.append({"basis": list(basis), "terms": len(exponents),
                      "validation_max_mm": error, "validation_outside": int((~inside).sum())})
        if best is None or error < best[0]:
            best = (error, basis, trial)
        if error <= tolerance:
            break
    if best is None:
        raise ValueError(f"{samples} samples are too few for every candidate basis: {tried}")
    info = {"design_limb_length_mm": float(design.limb_length), "load_N_Nmm": load.tolist(),
            "basis": best[1]._asdict(), "terms": len(best[2]["exponents"]), "samples": samples,
            "validation": validation, "validation_max_mm": best[0], "tried": tried,
            "solve_time_s": solve_time, "least_squares_time_s": time.perf_counter() - t0,
            "seed": seed, "minimax_steps": minimax_steps}
    return CorrectedIK(prepared(best[2]), info)


class HeldOut(NamedTuple):
    """A fitted corrected inverse against `equilibrium.solve_inverse` at poses it was not fitted
    on (`held_out`).

    Attributes:
        errors: (n, 6) |evaluator - solve_inverse| of each slider input, mm.
        poses: (n, 6) the poses [mm, rad], uniform in the region (`sample_region`).
        stroke_margin: (n,) each pose's distance to the strokes over its six rigid inputs, mm.
        corrected: (n, 6) solve_inverse's corrected values (inputs - rigid IK), mm.
    """

    errors: np.ndarray
    poses: np.ndarray
    stroke_margin: np.ndarray
    corrected: np.ndarray


def held_out(cik, design: Design, n: int, seed: int = 0, load=None) -> HeldOut:
    """`HeldOut` errors of a `CorrectedIK` at n poses uniform in its region (seed `seed`) against
    `solve_inverse` of `design` under `load` (N, N*mm; default the paper's). ValueError where
    a solve fails (the comparison would mean nothing there)."""
    load = reference.paper_load() if load is None else load
    poses = sample_region(cik, n, seed)
    eq = equilibrium.solve_inverse(design, poses, load)
    ours, status = cik.evaluate(poses)
    bad = ~np.asarray(eq.converged)
    if np.any(bad):
        raise ValueError(f"solve_inverse failed at {int(bad.sum())} of {n} held-out poses "
                         f"(first: {describe(Result(int(np.asarray(eq.result)[bad][0])))})")
    if np.any(status != 0):
        raise ValueError(f"{int(np.sum(status != 0))} sampled poses outside the region")
    rigid = cik.rigid(poses)[0]
    a = cik.arrays
    margin = np.min(np.minimum(rigid - a["stroke_min"], a["stroke_max"] - rigid), axis=1)
    return HeldOut(np.abs(ours - np.asarray(eq.inputs)), poses, margin,
                   np.asarray(eq.corrected))
