"""The library's figures (matplotlib; no pyplot state is left behind): designs, the deformed
mechanism, workspaces and their sections, section maps, the home deflection and Newton's
convergence, shared by experiments, notebooks and `optimize.explorer`.

Each function returns a matplotlib `Figure` (shown inline in Jupyter, saved by the experiments
with `savefig`); those that draw one panel take an optional `ax` to draw into instead
(`figure_and_axes`). Positions are in mm, stresses in MPa, corrections in um on the axes.

    figure_and_axes        a new figure with one axes, or the given axes' figure
    plot_designs           designs drawn at home (top and side view)
    plot_mechanism         the deformed mechanism in 3D, hinges' bending magnified, coloured
                           by stress
    plot_workspaces        the paper's Fig. 5: 3D boundaries and sections of the workspace
    plot_sections          workspace boundaries of several designs in one section
    plot_section_map       a correction, hinge-stress, PZT-stroke or first-frequency map over a
                           section
    plot_mode_shapes       natural modes drawn on the mechanism (`modes.Modes`)
    plot_frequency_response  Bode magnitude of the platform's dynamic compliance
    plot_deflection        the paper's Fig. 6: home deflection against the load
    plot_newton_history    Newton's residual per iteration (convergence histories)

The optimiser's figures (history, fronts) are in `optimize.plot`; those of one experiment are in
its module (`experiments.micro_stage`: PRBM errors, PZT-stroke maps; `experiments.verify_fe`: the
FE check).
"""

import matplotlib
import matplotlib.cm
import matplotlib.colors
import matplotlib.ticker
import numpy as np
from matplotlib.figure import Figure

from .analysis.workspace import workspace_boundary, workspace_section
from .core.units import rad_to_deg


def figure_and_axes(ax, figsize, **subplot):
    """A new figure with one axes, or the given axes' figure."""
    if ax is not None:
        return ax.figure, ax
    fig = Figure(figsize=figsize)
    return fig, fig.add_subplot(**subplot)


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


def plot_mechanism(design, eq, magnify: float = 10.0, ax=None, title: str | None = None,
                   vmax: float | None = None):
    """The deformed mechanism of a solved equilibrium in 3D, each element coloured by its peak
    von Mises stress.

    The limbs' deviation from their straight slider-to-platform chord (the hinges' bending) is
    magnified `magnify` times; the chord ends (sliders and platform points) are true to scale.
    Drawn: the sliders' strokes, the deformed limbs, the platform through its points.

    Args:
        design: The mechanism.
        eq: One `Equilibrium` (`solve_forward`, `solve_inverse`, `solve_micro`), pose (6,).
        magnify: Factor on the bending deviation (1: true shape).
        ax: A 3D axes to draw into, or None for a new figure.
        title: The title; by default the pose and the peak stress.
        vmax: Top of the stress colour scale, MPa (default: the peak stress).

    Returns:
        The matplotlib Figure.
    """
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    from . import geometry
    from .compliant.equilibrium import limb_shapes

    if np.shape(eq.pose) != (6,):
        raise ValueError(f"plot_mechanism draws one equilibrium, got poses {np.shape(eq.pose)}")
    shapes = limb_shapes(design, eq)
    nodes = shapes.nodes                                          # (6, n + 1, 3)
    start, end = nodes[:, :1], nodes[:, -1:]
    chord = end - start
    along = np.sum((nodes - start) * chord, -1, keepdims=True) / np.sum(chord**2, -1,
                                                                         keepdims=True)
    straight = start + along * chord
    drawn = straight + magnify * (nodes - straight)
    segments = np.stack([drawn[:, :-1], drawn[:, 1:]], axis=2).reshape(-1, 2, 3)
    stress = shapes.element_stress.reshape(-1)
    fig, ax = figure_and_axes(ax, (7, 6), projection="3d")
    norm = matplotlib.colors.Normalize(0.0, vmax or max(float(stress.max()), 1e-9))
    lines = Line3DCollection(segments, cmap="plasma", norm=norm, linewidths=3)
    lines.set_array(stress)
    ax.add_collection3d(lines)
    base = np.asarray(geometry.base_points(design))
    dirs = np.asarray(geometry.slider_directions(design))
    for k in range(base.shape[0]):
        stroke = base[k] + np.outer([float(design.stroke_min), float(design.stroke_max)],
                                    dirs[k])
        ax.plot(*stroke.T, color="C1", lw=5, alpha=0.6, solid_capstyle="butt",
                label="slider stroke" if k == 0 else None)
    ring = np.concatenate([end[:, 0], end[:1, 0]])
    ax.plot(*ring.T, color="C0", lw=2, label="platform")
    ax.plot(*start[:, 0].T, "s", color="C3", ms=4, label="slider")
    lim = 1.1 * float(np.max(np.abs(base[:, :2]))) + float(design.stroke_max)
    ends = base[:, None, :] + np.asarray([float(design.stroke_min),
                                          float(design.stroke_max)])[None, :, None] * dirs[:, None]
    low = min(0.0, float(np.min(ends[..., 2])), float(np.min(nodes[..., 2])))
    high = 1.1 * float(np.max(nodes[..., 2]))
    ax.set(xlim=(-lim, lim), ylim=(-lim, lim), zlim=(low, high),
           xlabel="x (mm)", ylabel="y (mm)", zlabel="z (mm)")
    ax.set_box_aspect((2 * lim, 2 * lim, high - low), zoom=1.1)
    ax.view_init(elev=22, azim=-60)
    pose = np.asarray(eq.pose)
    ax.set_title(title or (
        f"pose [{', '.join(f'{v:.3g}' for v in pose[:3])}] mm, "
        f"[{', '.join(f'{v:.3g}' for v in rad_to_deg(pose[3:]))}] deg; "
        f"peak {float(stress.max()):.0f} MPa\n(bending magnified {magnify:g} x)"), fontsize=9)
    fig.colorbar(lines, ax=ax, shrink=0.5, pad=0.22, label="element von Mises stress (MPa)")
    ax.legend(loc="upper right", fontsize=7)
    return fig


def plot_sections(designs: dict, plane: str = "xy", orientation=(0.0, 0.0, 0.0), ax=None):
    """Workspace boundaries of several designs in one section through home.

    Args:
        designs: {label: Design}.
        plane: "xy" (z = 0), "xz" (y = 0) or "yz" (x = 0).
        orientation: Fixed platform angles [rx, ry, rz] in rad.
        ax: Axes to draw into, or None for a new figure.

    Returns:
        The matplotlib Figure.
    """
    fig, ax = figure_and_axes(ax, (5.5, 5))
    for k, (label, d) in enumerate(designs.items()):
        boundary = workspace_section(d, plane, orientation)
        ax.fill(*boundary.T, alpha=0.15, color=f"C{k}")
        ax.plot(*boundary.T, color=f"C{k}", lw=1.5, label=label)
    ax.plot(0, 0, "k+", ms=10)
    other = {"xy": "z", "xz": "y", "yz": "x"}[plane]
    ax.set(aspect="equal", xlabel=f"{plane[0]} (mm)", ylabel=f"{plane[1]} (mm)",
           title=f"Workspace boundary, section {other} = 0")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


_MAP_QUANTITIES = {
    "correction": (1e3, "max |corrected value| (um)", "viridis"),
    "hinge_stress": (1.0, "peak hinge von Mises stress (MPa)", "magma"),
    "stroke_share": (1.0, "needed extension / half the PZT stroke", "viridis"),
    "first_frequency": (1.0, "first natural frequency (Hz)", "cividis"),
    "capacity": (1.0, "load capacity (multiples of the load)", "plasma"),
}


def plot_section_map(m, quantity: str = "correction", ax=None, allowable: float | None = None,
                     title: str | None = None, log: bool = False):
    """One map over a workspace section (`maps.SectionMap`): the corrected values (um), the
    peak hinge stress (MPa), the PZT stroke share, the first natural frequency (Hz) or the load
    capacity (multiples of the map's load), with the kinematic boundary and, where given, the
    allowable hinge stress as a dashed line.

    Args:
        m: A `maps.SectionMap` (`maps.correction_map`, `maps.stroke_map`,
            `maps.frequency_map`, `maps.capacity_map`).
        quantity: "correction", "hinge_stress", "stroke_share", "first_frequency" or
            "capacity".
        ax: Axes to draw into, or None for a new figure.
        allowable: Allowable hinge stress (MPa) to draw, or None.
        title: The title (default: the quantity, the plane and its range).
        log: A logarithmic colour scale (a capacity spanning decades).

    Returns:
        The matplotlib Figure.
    """
    if quantity not in _MAP_QUANTITIES:
        raise ValueError(f"quantity must be one of {sorted(_MAP_QUANTITIES)}, got {quantity!r}")
    scale, label, cmap = _MAP_QUANTITIES[quantity]
    if getattr(m, quantity) is None:
        raise ValueError(f"the map holds no {quantity} (see maps.capacity_map)")
    values = scale * np.asarray(getattr(m, quantity), float)
    if not np.isfinite(values).any():
        raise ValueError(f"the map holds no {quantity} (see maps.correction_map, stroke_map, "
                         "frequency_map)")
    fig, ax = figure_and_axes(ax, (5.8, 4.8))
    norm, zero = None, np.zeros(values.shape, bool)
    if log:                 # zeros (none of the quantity) drawn grey, below the scale
        positive = values[values > 0]
        norm = matplotlib.colors.LogNorm(positive.min(), positive.max())
        zero = values <= 0
        values = np.where(zero, positive.min() / 10, values)
        cmap = matplotlib.colormaps[cmap].with_extremes(under="0.7")
    mesh = ax.pcolormesh(m.axis, m.axis, values, cmap=cmap, shading="auto", norm=norm)
    fig.colorbar(mesh, ax=ax, label=label, extend="min" if zero.any() else "neither")
    if zero.any():
        ax.fill([], [], color="0.7", label="none (0)")
    values = np.where(zero, 0.0, values)
    ax.plot(*np.asarray(m.boundary).T, color="0.4", lw=1, label="kinematic workspace")
    stress = np.asarray(m.hinge_stress, float)
    if allowable is not None and np.nanmax(stress) >= allowable:
        ax.contour(m.axis, m.axis, stress, levels=[allowable], colors="C3", linestyles="--",
                   linewidths=1.2)
        ax.plot([], [], "--", color="C3", label=f"hinge stress {allowable:.0f} MPa")
    if quantity == "stroke_share" and np.nanmax(values) >= 1.0:
        ax.contour(m.axis, m.axis, values, levels=[1.0], colors="k", linewidths=1.5)
        ax.plot([], [], color="k", label="stroke's end")
    other = {"xy": "z", "xz": "y", "yz": "x"}[m.plane]
    name, _, unit = label.partition(" (")
    unit = unit.rstrip(")") if unit else ""
    ax.set(aspect="equal", xlabel=f"{m.plane[0]} (mm)", ylabel=f"{m.plane[1]} (mm)",
           title=title or f"{name}, section {other} = 0\n"
                          f"{np.nanmin(values):.3g} .. {np.nanmax(values):.3g} {unit}")
    ax.legend(loc="lower right", fontsize=7)
    return fig


def plot_deflection(loads, curves: dict, ax=None):
    """The paper's Fig. 6: the platform's z-deflection at home against the load.

    Args:
        loads: (n,) loads along -z in N.
        curves: {label: (n,) deflections in mm}; labels containing "linear" are dashed.
        ax: Axes to draw into, or None for a new figure.

    Returns:
        The matplotlib Figure.
    """
    fig, ax = figure_and_axes(ax, (6.5, 4.2))
    for k, (label, deflection) in enumerate(curves.items()):
        style = "--" if "linear" in label else "o-"
        ax.plot(loads, 1e3 * np.asarray(deflection), style, color=f"C{k // 2}", label=label)
    ax.set(xlabel="load along -z (N)", ylabel="platform z-deflection at home (um)",
           title="Home deflection under a platform load (paper Fig. 6)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_newton_history(histories: dict, tol: float | None = None, ax=None):
    """Newton's convergence: the max abs residual (N or N*mm) per iteration, log scale.

    Args:
        histories: {label: (k + 1,) residuals} (`equilibrium.newton_history`).
        tol: The convergence tolerance to draw, in the residual's units, or None.
        ax: Axes to draw into, or None for a new figure.

    Returns:
        The matplotlib Figure.
    """
    fig, ax = figure_and_axes(ax, (6, 4))
    for label, h in histories.items():
        h = np.asarray(h, float)
        ax.semilogy(np.arange(h.shape[0]), np.maximum(h, 1e-300), "o-", label=label)
    if tol is not None:
        ax.axhline(tol, color="k", ls=":", label=f"tolerance {tol:g}")
    ax.set(xlabel="Newton iteration", ylabel="max |residual| (N, N mm)",
           title="Newton-Raphson convergence")
    ax.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(integer=True))
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def plot_mode_shapes(design, modes, which=None, amplitude: float | None = None,
                     title: str | None = None):
    """Natural modes drawn on the mechanism: for each mode the limbs and platform at the
    equilibrium (grey) and moved along the mode (coloured by how far each node moves), one 3D
    panel per mode.

    Args:
        design: The mechanism.
        modes: One `modes.Modes` (`modes.solve_modes`, `modes_at`), not a batch.
        which: Indices of the modes to draw (default: the first six).
        amplitude: The largest nodal translation drawn, mm (default: 15 % of the limb length).
        title: The figure's title (default: the pose).

    Returns:
        The matplotlib Figure.
    """
    from mpl_toolkits.mplot3d.art3d import Line3DCollection

    from .compliant.equilibrium import limb_shapes

    freq = np.asarray(modes.frequencies_hz)
    if freq.ndim != 1:
        raise ValueError(f"plot_mode_shapes draws the modes of one equilibrium, got "
                         f"frequencies of shape {freq.shape}")
    which = list(range(min(6, freq.size))) if which is None else list(which)
    amplitude = 0.15 * float(design.limb_length) if amplitude is None else float(amplitude)
    nodes = limb_shapes(design, modes.equilibrium).nodes                 # (6, n + 1, 3)
    shapes = np.asarray(modes.nodal_shapes)[..., :3]                      # (k, 6, n + 1, 3)
    share = np.asarray(modes.platform_participation)
    cols = min(3, len(which))
    rows = -(-len(which) // cols)
    fig = Figure(figsize=(4.2 * cols, 3.9 * rows))
    norm = matplotlib.colors.Normalize(0.0, amplitude)
    for i, k in enumerate(which):
        ax = fig.add_subplot(rows, cols, i + 1, projection="3d")
        moved = nodes + amplitude * shapes[k]
        for limb in nodes:
            ax.plot(*limb.T, color="0.75", lw=1)
        ring = np.concatenate([nodes[:, -1], nodes[:1, -1]])
        ax.plot(*ring.T, color="0.6", lw=1)
        segments = np.stack([moved[:, :-1], moved[:, 1:]], axis=2).reshape(-1, 2, 3)
        distance = amplitude * np.linalg.norm(0.5 * (shapes[k][:, :-1] + shapes[k][:, 1:]), axis=-1)
        lines = Line3DCollection(segments, cmap="viridis", norm=norm, linewidths=2.5)
        lines.set_array(distance.reshape(-1))
        ax.add_collection3d(lines)
        ring = np.concatenate([moved[:, -1], moved[:1, -1]])
        ax.plot(*ring.T, color="C3", lw=2)
        lim = float(np.max(np.abs(nodes[..., :2]))) * 1.1
        ax.set(xlim=(-lim, lim), ylim=(-lim, lim), zlim=(0, 1.15 * float(np.max(nodes[..., 2]))))
        ax.set_box_aspect((1, 1, 0.6))
        ax.tick_params(labelsize=6)
        ax.view_init(elev=20, azim=-60)
        ax.set_title(f"mode {k + 1}: {freq[k]:.1f} Hz\nplatform share {share[k]:.2f}", fontsize=9)
    pose = np.asarray(modes.equilibrium.pose)
    fig.suptitle(title or f"Mode shapes at pose [{', '.join(f'{v:.3g}' for v in pose[:3])}] mm "
                 f"(largest motion drawn {amplitude:.0f} mm; grey: the equilibrium)", fontsize=10)
    fig.colorbar(matplotlib.cm.ScalarMappable(norm=norm, cmap="viridis"), ax=fig.axes,
                 shrink=0.6, label="drawn nodal motion (mm)")
    return fig


_FRF_LABELS = ("x", "y", "z", "rx", "ry", "rz")


def plot_frequency_response(frequencies_hz, response, title: str | None = None):
    """Bode magnitude of the platform's dynamic compliance (`modes.frequency_response`): the
    direct terms, translation per force in um/N and rotation per moment in urad/(N m), on
    log-log axes (two panels).

    Args:
        frequencies_hz: (n_f,) Hz.
        response: {label: complex (n_f, 6, 6)} (or one array) in the toolkit's units (mm/N,
            rad/(N*mm)); the curves are labelled by the keys.
        title: The figure's title.

    Returns:
        The matplotlib Figure.
    """
    if not isinstance(response, dict):
        response = {"": response}
    f = np.asarray(frequencies_hz, float)
    fig = Figure(figsize=(10, 4.2))
    axes = fig.subplots(1, 2)
    styles = ["-", "--", ":", "-."]
    for j, (name, h) in enumerate(response.items()):
        h = np.asarray(h)
        if h.shape != (f.size, 6, 6):
            raise ValueError(f"response {name!r} must have shape ({f.size}, 6, 6), got {h.shape}")
        for i in range(6):
            ax_, scale = (axes[0], 1e3) if i < 3 else (axes[1], 1e6 * 1e3)
            ax_.loglog(f, scale * np.abs(h[:, i, i]), styles[j % 4], color=f"C{i % 3}",
                       lw=1.3, label=f"{name} {_FRF_LABELS[i]}".strip())
    axes[0].set(xlabel="frequency (Hz)", ylabel="|compliance| (um/N)",
                title="translation per force (direct terms)")
    axes[1].set(xlabel="frequency (Hz)", ylabel="|compliance| (urad/(N m))",
                title="rotation per moment (direct terms)")
    for a in axes:
        a.grid(alpha=0.3, which="both")
        a.legend(fontsize=7, ncol=2)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return fig
