"""Figures shared by experiments and notebooks (matplotlib; no pyplot state is left behind)."""

import matplotlib
import numpy as np
from matplotlib.figure import Figure

from .units import rad_to_deg
from .workspace import workspace_boundary, workspace_section


def plot_workspaces(designs: dict, orientation=(0.0, 0.0, 0.0), volumes: dict | None = None):
    """The paper's Fig. 5: constant-orientation workspaces side by side.

    One row per design: the 3D boundary, its section by the plane z = 0 (xy) and by y = 0 (xz),
    all positions in mm relative to home. The sections of every design are overlaid in grey on the
    others' for comparison; all rows share axis limits.

    Args:
        designs: {label: Design}, e.g. {"(a)": paper_design("a"), "(b)": paper_design("b")}.
        orientation: Fixed platform angles [rx, ry, rz] in rad.
        volumes: Optional {label: volume in mm^3} shown in the row titles.

    Returns:
        The matplotlib Figure.
    """
    surfaces = {k: workspace_boundary(d, orientation) for k, d in designs.items()}
    sections = {k: {p: workspace_section(d, p, orientation) for p in ("xy", "xz")}
                for k, d in designs.items()}
    lim = 1.1 * max(np.abs(np.stack(s)).max() for s in surfaces.values())
    fig = Figure(figsize=(13, 4.2 * len(designs)))
    cmap = matplotlib.colormaps["viridis"]
    angles = ", ".join(f"{a:.3g}" for a in rad_to_deg(np.asarray(orientation)))
    fig.suptitle(f"Constant-orientation workspace at [rx, ry, rz] = [{angles}] deg "
                 "(positions relative to home)")
    for row, (label, (x, y, z)) in enumerate(surfaces.items()):
        title = f"structure {label}"
        if volumes and label in volumes:
            title += f": {volumes[label]:.1f} mm$^3$"
        ax = fig.add_subplot(len(designs), 3, 3 * row + 1, projection="3d")
        ax.plot_surface(x, y, z, linewidth=0.2, edgecolor="k", alpha=0.85,
                        facecolors=cmap((z - z.min()) / np.ptp(z)))
        ax.set(xlim=(-lim, lim), ylim=(-lim, lim), zlim=(-lim, lim), title=title,
               xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)")
        ax.set_box_aspect((1, 1, 1))
        for col, plane in enumerate(("xy", "xz"), start=2):
            ax = fig.add_subplot(len(designs), 3, 3 * row + col)
            for other, secs in sections.items():
                if other != label:
                    ax.plot(*secs[plane].T, color="0.7", lw=1, label=f"{other}")
            ax.fill(*sections[label][plane].T, alpha=0.3, color="C0")
            ax.plot(*sections[label][plane].T, color="C0", lw=1.5, label=f"{label}")
            ax.plot(0, 0, "k+", ms=10)
            ax.set(xlim=(-lim, lim), ylim=(-lim, lim), aspect="equal",
                   xlabel=f"{plane[0]} (mm)", ylabel=f"{plane[1]} (mm)",
                   title=f"{label}: section {'z' if plane == 'xy' else 'y'} = 0")
            ax.grid(alpha=0.3)
            ax.legend(loc="upper right", fontsize=8)
    fig.tight_layout()
    return fig
