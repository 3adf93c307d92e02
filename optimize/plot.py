"""The optimiser's figures (matplotlib; no pyplot state is left behind): a run's history and the
workspace-against-correction fronts.

    plot_history     an optimisation run's history (objective, violation, measures) per step
    plot_front       workspace (mm^3) against max correction (um): Pareto fronts and reference
                     designs

Each returns a matplotlib `Figure`; `plot_front` takes an optional `ax` to draw into instead.
"""

import numpy as np
from matplotlib.figure import Figure

from mechanism.plot import figure_and_axes


def plot_history(history: list, title: str = "Optimisation history"):
    """An optimisation run's history (`optimize.optimizer.optimize`'s `Run.history`): the
    objective, the largest constraint violation, the workspace (mm^3) and the smooth max
    correction (um) per step, outer iterations marked.

    Returns:
        The matplotlib Figure.
    """
    if not history:
        raise ValueError("the history is empty")
    step = np.asarray([r["step"] for r in history])
    get = lambda key: np.asarray([float(r[key]) for r in history])  # noqa: E731
    fig = Figure(figsize=(11, 6.5))
    panels = (("objective", 1.0, "objective (augmented Lagrangian, scaled)", "linear"),
              ("max_violation", 1.0, "largest constraint violation (<= 0: feasible)", "linear"),
              ("workspace_mm3", 1.0, "workspace (mm$^3$)", "linear"),
              ("smooth_max_correction_mm", 1e3, "smooth max correction (um)", "linear"))
    outer = np.asarray([r["outer"] for r in history])
    starts = step[np.r_[True, np.diff(outer) != 0]]
    for k, (key, scale, label, yscale) in enumerate(panels):
        ax = fig.add_subplot(2, 2, k + 1)
        ax.plot(step, scale * get(key), ".-", color=f"C{k}")
        for s in starts[1:]:
            ax.axvline(s, color="0.7", lw=0.8, ls="--")
        if key == "max_violation":
            ax.axhline(0.0, color="k", lw=0.8)
        ax.set(xlabel="step", ylabel=label, yscale=yscale)
        ax.grid(alpha=0.3)
    fig.suptitle(f"{title} (dashed: a new outer iteration)")
    fig.tight_layout()
    return fig


def plot_front(points: dict, references: dict | None = None, fronts: dict | None = None,
               ax=None, title: str = "Workspace versus correction magnitude, 27 N"):
    """Workspace against max correction: each method's designs (filled: feasible, open: not),
    its front as a line, and reference designs as stars.

    Args:
        points: {method label: [row with "workspace_mm3", "max_correction_mm", "feasible"]}.
        references: {label: such a row} drawn as stars (the paper's designs).
        fronts: {method label: [rows of its non-dominated front]} drawn as lines.
        ax: Axes to draw into, or None for a new figure.

    Returns:
        The matplotlib Figure.
    """
    fig, ax = figure_and_axes(ax, (8, 5.5))
    markers = "o^sDv"
    for k, (label, rows) in enumerate(points.items()):
        for feasible in (True, False):
            sel = [r for r in rows if bool(r["feasible"]) == feasible]
            if sel:
                ax.plot([r["workspace_mm3"] for r in sel],
                        [1e3 * r["max_correction_mm"] for r in sel], markers[k % 5],
                        color=f"C{k}", mfc=None if feasible else "none", alpha=0.8,
                        label=label if feasible else f"{label}, infeasible")
        front = (fronts or {}).get(label)
        if front:
            ax.plot([r["workspace_mm3"] for r in front],
                    [1e3 * r["max_correction_mm"] for r in front], "-", color=f"C{k}", lw=1)
    for k, (label, row) in enumerate((references or {}).items()):
        ax.plot(row["workspace_mm3"], 1e3 * row["max_correction_mm"], "*", ms=14,
                color=("k", "C3", "C5", "C6")[k % 4],
                label=label + ("" if row.get("feasible", True) else " (violates a constraint)"))
    ax.set(xlabel="stress-limited workspace (mm$^3$)",
           ylabel="max |correction| at the checking poses (um)", title=title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig
