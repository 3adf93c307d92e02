"""Two objectives, workspace (maximised) and max correction (minimised): the epsilon-constraint
sweep, the non-dominated filter and the hypervolume.

Points are (workspace mm^3, max correction mm). The hypervolume is that of the minimisation
problem (-workspace, correction) against one reference point (0 mm^3, `reference_correction`):
the area of the (workspace, correction) plane that the points dominate above zero workspace and
below the reference correction, mm^3 * mm.
"""

import dataclasses
import time

import numpy as np

from .optimizer import Problem, Run, Settings, optimize


def non_dominated(points) -> np.ndarray:
    """Indices of the points (n, 2) = (workspace, correction) that no other point dominates (at
    least as large a workspace and as small a correction, one of them strictly), in order of
    increasing workspace. Non-finite points are dropped."""
    p = np.asarray(points, float).reshape(-1, 2)
    keep = []
    for i, (w, c) in enumerate(p):
        if not np.all(np.isfinite(p[i])):
            continue
        better = (p[:, 0] >= w) & (p[:, 1] <= c) & ((p[:, 0] > w) | (p[:, 1] < c))
        better &= np.all(np.isfinite(p), axis=1)
        if not np.any(better):
            keep.append(i)
    keep = np.asarray(keep, int)
    return keep[np.argsort(p[keep, 0], kind="stable")] if len(keep) else keep


def hypervolume(points, reference_correction) -> float:
    """The area (mm^3 * mm) dominated by the points (n, 2) = (workspace mm^3, correction mm)
    between workspace 0 and correction `reference_correction` (see the module docstring)."""
    p = np.asarray(points, float).reshape(-1, 2)
    p = p[np.all(np.isfinite(p), axis=1) & (p[:, 0] > 0) & (p[:, 1] < reference_correction)]
    if not len(p):
        return 0.0
    p = p[non_dominated(p)]   # increasing workspace, hence increasing correction
    # The workspaces in (w_{i-1}, w_i] are dominated down to c_i, the least correction of the
    # points with a workspace >= w_i.
    widths = np.diff(np.concatenate([[0.0], p[:, 0]]))
    return float(np.sum(widths * (reference_correction - p[:, 1])))


@dataclasses.dataclass
class Sweep:
    """An epsilon-constraint sweep.

    Attributes:
        eps: (k,) the bounds on the smooth max correction, mm.
        runs: The k `optimizer.Run`s (each warm-started from the previous one's design).
        wall_s: Wall time of the whole sweep, s (compile included).
        evaluations: Objective evaluations (with gradients) used in all.
    """

    eps: np.ndarray
    runs: list
    wall_s: float
    evaluations: int


def epsilon_sweep(problem: Problem, u0, eps, settings: Settings | None = None, *,
                  progress: bool = True, checkpoint_folder=None) -> Sweep:
    """Maximises the workspace subject to smooth max correction <= eps_k for each eps_k in turn
    (mm, in the order given: loosest first is the usual), each run warm-started from the last
    run's design (the feasible one where there is one).

    Args:
        problem, settings: As `optimizer.optimize`.
        u0: The first run's start.
        eps: The bounds, mm.
        progress: tqdm bars.
        checkpoint_folder: Where each run checkpoints (`point_<k>`) and resumes from.
    """
    t0 = time.perf_counter()
    settings = settings or Settings()
    runs, u = [], np.asarray(u0, float)
    for k, e in enumerate(np.asarray(eps, float)):
        stem = None if checkpoint_folder is None else f"{checkpoint_folder}/point_{k:02d}"
        run: Run = optimize(problem, u, e, settings, checkpoint=stem,
                            checkpoint_every=settings.inner_steps if stem else 0, resume=True,
                            progress=progress, label=f"eps {1e3 * e:.1f} um")
        runs.append(run)
        u = run.u
    return Sweep(np.asarray(eps, float), runs, time.perf_counter() - t0,
                 sum(r.evaluations for r in runs))


def default_eps(reference_correction_mm, n: int = 12, high: float = 1.6, low: float = 0.3):
    """n bounds from high to low times a reference correction (mm), geometrically spaced."""
    if n < 1:
        raise ValueError(f"n must be >= 1, got {n}")
    return reference_correction_mm * np.geomspace(high, low, n)

