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


def plot_designs(designs: dict, notes: dict | None = None):
    """Drawings of designs side by side: a top view and a side view (x-z) of each at home.

    Drawn: the base points B_i, each slider's stroke (B_i + s a_i, s from stroke_min to
    stroke_max, mm; a thick line), the limbs (B_i to the platform point, hinges marked by their
    lengths), and the platform circle through its points, all in mm in the base frame.

    Args:
        designs: {label: Design}.
        notes: Optional {label: text} printed under each title (a design's numbers).

    Returns:
        The matplotlib Figure.
    """
    from . import geometry

    fig = Figure(figsize=(6.2 * len(designs), 11))
    lim = 1.15 * max(float(d.base_radius) + float(d.stroke_max) for d in designs.values())
    for col, (label, d) in enumerate(designs.items()):
        base = np.asarray(geometry.base_points(d))
        dirs = np.asarray(geometry.slider_directions(d))
        height = float(geometry.home_height(d))
        plat = np.asarray(geometry.platform_points(d)) + np.array([0.0, 0.0, height])
        strokes = np.asarray([float(d.stroke_min), float(d.stroke_max)])
        fraction = float(d.hinge_length / d.limb_length)
        for row, (i, j, name) in enumerate(((0, 1, "top view"), (0, 2, "side view"))):
            ax = fig.add_subplot(2, len(designs), row * len(designs) + col + 1)
            for k in range(len(base)):
                stroke = base[k][None, :] + strokes[:, None] * dirs[k][None, :]
                ax.plot(stroke[:, i], stroke[:, j], color="C1", lw=4, solid_capstyle="butt",
                        label="slider stroke" if k == 0 else None)
                limb = np.stack([base[k], plat[k]])
                ax.plot(limb[:, i], limb[:, j], color="0.3", lw=1.2,
                        label="limb" if k == 0 else None)
                for end in (fraction, 1 - fraction):   # the hinges' inner ends
                    p = base[k] + end * (plat[k] - base[k])
                    ax.plot(p[i], p[j], "k|" if row else "k.", ms=6)
                ax.annotate(str(k + 1), base[k][[i, j]], textcoords="offset points",
                            xytext=(4, 4), fontsize=8)
            ring = np.linspace(0, 2 * np.pi, 97)
            r = float(d.platform_radius)
            circle = np.stack([r * np.cos(ring), r * np.sin(ring), np.full_like(ring, height)], 1)
            ax.plot(circle[:, i], circle[:, j], color="C0", lw=1.5, label="platform")
            ax.plot(plat[:, i], plat[:, j], "o", color="C0", ms=4)
            ax.plot(base[:, i], base[:, j], "s", color="C3", ms=4, label="base point")
            title = f"{label}: {name}"
            if notes and label in notes and row == 0:
                title += "\n" + notes[label]
            ax.set(aspect="equal", xlabel=f"{'xyz'[i]} (mm)", ylabel=f"{'xyz'[j]} (mm)",
                   title=title, xlim=(-lim, lim),
                   ylim=(-lim, lim) if row == 0 else (-0.25 * lim, 1.1 * max(lim, height)))
            ax.grid(alpha=0.3)
            if col == 0:
                ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    return fig
