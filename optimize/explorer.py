"""An interactive design explorer: controls for the slider angles and tilts, the hinge radius and
length, the platform radii and alpha; each change redraws the mechanism, its workspace section, the
correction map and the hinge stresses (`notebooks/02_design_explorer.ipynb`).

`Explorer.update(**controls)` does the work and needs no browser (it is what the tests call);
`Explorer.widget()` wraps it in ipywidgets sliders (`pip install -e ".[notebooks]"`). The controls
are in the user's units (degrees, mm) and range over the optimiser's box bounds
(`parametrization.BOUNDS`, with their reasons); the slider angles are psi, from the radial
direction of each base point (psi = 0 is structure (b), -55 / +55 deg alternating is (a)), two
values each under three-fold symmetry (limbs 2k and 2k + 1). The solves are jit-compiled once;
a changed design reuses the compiled programs (every float of a design is traced).
"""

import dataclasses
import io
import time

import numpy as np
from matplotlib.figure import Figure

import mechanism as mech
import mechanism.plot  # noqa: F401
from mechanism.core.units import DEG
from mechanism.design import N_LIMBS, attachment_angles

from . import objectives
from .parametrization import BOUNDS


# control: (design field, pair member or None, factor from the control's unit to mm / rad, unit)
CONTROLS = {
    "psi_0": ("slider_angles", 0, DEG, "deg"),
    "psi_1": ("slider_angles", 1, DEG, "deg"),
    "tilt_0": ("slider_tilts", 0, DEG, "deg"),
    "tilt_1": ("slider_tilts", 1, DEG, "deg"),
    "hinge_radius": ("hinge_radius", None, 1.0, "mm"),
    "hinge_length": ("hinge_length", None, 1.0, "mm"),
    "platform_radius": ("platform_radius", None, 1.0, "mm"),
    "base_radius": ("base_radius", None, 1.0, "mm"),
    "alpha": ("alpha", None, DEG, "deg"),
}

DEFAULT_POSE = (1.0, 0.0, 1.0, 0.0, 0.0, 1.0)
"""The pose drawn and whose hinge stresses are shown: [x, y, z mm from home, rx, ry, rz deg]."""


def controls_of(design: mech.Design) -> dict:
    """The explorer's control values (deg, mm) of a three-fold symmetric design."""
    psi = (np.asarray(design.slider_angles) - np.asarray(attachment_angles(design.alpha))
           - 90.0 * DEG)
    psi = (psi + np.pi) % (2 * np.pi) - np.pi
    tilts = np.asarray(design.slider_tilts)
    return {"psi_0": float(psi[0] / DEG), "psi_1": float(psi[1] / DEG),
            "tilt_0": float(tilts[0] / DEG), "tilt_1": float(tilts[1] / DEG),
            "hinge_radius": float(design.hinge_radius),
            "hinge_length": float(design.hinge_length),
            "platform_radius": float(design.platform_radius),
            "base_radius": float(design.base_radius), "alpha": float(design.alpha) / DEG}


def control_ranges() -> dict:
    """{control: (low, high, unit)} in the control's unit: the optimiser's box bounds."""
    return {name: (round(BOUNDS[field].low / scale, 9), round(BOUNDS[field].high / scale, 9), unit)
            for name, (field, _, scale, unit) in CONTROLS.items()}


def design_from_controls(base: mech.Design, values: dict) -> mech.Design:
    """`base` with the controls' values (deg, mm) applied; validated (`Design`).

    Raises:
        ValueError: an unknown control, or a design that `Design` rejects.
    """
    unknown = sorted(set(values) - set(CONTROLS))
    if unknown:
        raise ValueError(f"unknown controls {unknown}; known: {sorted(CONTROLS)}")
    full = {**controls_of(base), **values}
    fields = {}
    for name, (field, member, scale, _) in CONTROLS.items():
        if member is None:
            fields[field] = float(full[name]) * scale
    pairs = lambda a, b: np.tile([a, b], N_LIMBS // 2)  # noqa: E731
    alpha = fields["alpha"]
    fields["slider_angles"] = (np.asarray(attachment_angles(alpha, xp=np)) + 90.0 * DEG
                               + pairs(full["psi_0"], full["psi_1"]) * DEG)
    fields["slider_tilts"] = pairs(full["tilt_0"], full["tilt_1"]) * DEG
    return dataclasses.replace(base, **fields)


def _area(boundary):
    """Area (mm^2) inside a closed boundary (m, 2) mm (the shoelace formula)."""
    x, y = np.asarray(boundary).T
    return 0.5 * abs(float(np.dot(x, np.roll(y, 1)) - np.dot(y, np.roll(x, 1))))


class Explorer:
    """The design explorer's state and drawing (see the module docstring).

    Args:
        base: The starting design (default: the paper's structure (b)); its materials, strut,
            strokes and mesh are kept.
        pose: The pose drawn, [x, y, z mm from home, rx, ry, rz deg].
        load_n: Platform load along -z, N (the paper's 27 N).
        grid: Points per side of the correction map (grid x grid inverse solves).
        dpi: Resolution of the PNG the widget shows (`png`, rendered by each update).
    """

    def __init__(self, base: mech.Design | None = None, pose=DEFAULT_POSE,
                 load_n: float = objectives.LOAD_N, grid: int = 15, dpi: int = 72):
        self.base = mech.paper_design("b") if base is None else base
        self.reference = self.base
        self.values = controls_of(self.base)
        self.pose = np.asarray(mech.pose_from_degrees(pose))
        self.load = np.asarray(objectives.load_wrench(load_n))
        self.grid = grid
        self.allowable = float(objectives.allowable_stress(self.base))
        self.figure = Figure(figsize=(14, 10))
        self.dpi = dpi
        self.png = None
        self.last = None
        self._reference = None

    def update(self, **values) -> dict:
        """Applies new control values (deg, mm), recomputes and redraws `figure`.

        Returns:
            {"valid": bool, "error": the reason where not, "design", "max_correction_um" (over
            the map), "peak_hinge_stress_mpa" (at the pose), "pose_result" (its words),
            "area_mm2" (the xy section's), "violated" (design_margins below zero), "seconds"
            (computation), "draw_seconds" (drawing and rendering the PNG, `png`)}.

        Raises:
            ValueError: an unknown control (a bad value is reported, not raised).
        """
        unknown = sorted(set(values) - set(CONTROLS))
        if unknown:
            raise ValueError(f"unknown controls {unknown}; known: {sorted(CONTROLS)}")
        t0 = time.perf_counter()
        self.values = {**self.values, **values}
        fig = self.figure
        fig.clear()
        try:
            design = design_from_controls(self.base, self.values)
            eq = mech.solve_inverse(design, self.pose, load=self.load)
            m = mech.maps.correction_map(design, "xy", self.grid, load=self.load)
            section = mech.workspace.workspace_section(design, "xz")
        except ValueError as error:         # a rejected design, or one with no workspace
            fig.text(0.5, 0.5, f"invalid design:\n{error}", ha="center", va="center",
                     fontsize=12, color="C3")
            self.last = {"valid": False, "error": str(error), "design": None}
            return self.last
        margins = {k: float(np.min(v)) for k, v in mech.design_margins(design).items()}
        violated = sorted(k for k, v in margins.items() if v < 0)
        if self._reference is None:
            self._reference = (mech.workspace.workspace_section(self.reference, "xz"),
                               _area(mech.workspace.workspace_section(self.reference, "xy")))
        reference, reference_area = self._reference
        area = _area(m.boundary)
        seconds = time.perf_counter() - t0

        t1 = time.perf_counter()
        mech.plot.plot_mechanism(design, eq, magnify=10.0,
                                 ax=fig.add_subplot(2, 2, 1, projection="3d"))
        ax = fig.add_subplot(2, 2, 2)
        ax.fill(*section.T, alpha=0.2, color="C0")
        ax.plot(*section.T, color="C0", lw=1.5, label="this design")
        ax.plot(*reference.T, color="0.5", lw=1, ls="--", label="starting design")
        ax.set(aspect="equal", xlabel="x (mm)", ylabel="z (mm)",
               title=f"Workspace section y = 0\n(section z = 0: {area:.1f} mm$^2$, starting "
                     f"design {reference_area:.1f} mm$^2$)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
        mech.plot.plot_section_map(m, "correction", ax=fig.add_subplot(2, 2, 3),
                                   allowable=self.allowable)
        self._stress_bars(fig.add_subplot(2, 2, 4), design, eq)
        status = "valid" if not violated else "violates " + ", ".join(violated)
        fig.suptitle(f"Design explorer: {status}; pose {mech.describe(eq.result)}", fontsize=11)
        # a fixed layout: tight_layout would render the figure once more (0.3-0.4 s measured)
        fig.subplots_adjust(left=0.05, right=0.95, bottom=0.06, top=0.9, wspace=0.35,
                            hspace=0.35)
        buffer = io.BytesIO()
        fig.savefig(buffer, format="png", dpi=self.dpi)   # the rendering the widget shows
        self.png = buffer.getvalue()
        draw = time.perf_counter() - t1
        self.last = {"valid": True, "error": None, "design": design,
                     "max_correction_um": 1e3 * float(np.nanmax(m.correction)),
                     "peak_hinge_stress_mpa": float(np.max(eq.hinge_stress)),
                     "pose_result": mech.describe(eq.result), "area_mm2": area,
                     "violated": violated, "seconds": seconds, "draw_seconds": draw}
        return self.last

    def _stress_bars(self, ax, design, eq):
        stress = np.asarray(eq.hinge_stress)                        # (6, 2) MPa
        limbs = np.arange(1, N_LIMBS + 1)
        ax.bar(limbs - 0.2, stress[:, 0], 0.4, label="base hinge")
        ax.bar(limbs + 0.2, stress[:, 1], 0.4, label="platform hinge")
        ax.axhline(self.allowable, color="C3", ls="--",
                   label=f"allowable {self.allowable:.0f} MPa")
        ax.axhline(float(design.hinge_material.yield_strength), color="k", ls=":",
                   label=f"yield {float(design.hinge_material.yield_strength):.0f} MPa")
        ax.set(xlabel="limb", ylabel="peak von Mises stress (MPa)", xticks=limbs,
               title=f"Hinge stresses at the pose, {-self.load[2]:.0f} N")
        ax.legend(fontsize=8)

    def widget(self):
        """ipywidgets sliders (one per control, over its range) and the figure; a released
        slider calls `update`. Needs ipywidgets and IPython (the "notebooks" extra)."""
        import ipywidgets
        from IPython.display import Image, display

        out = ipywidgets.Output()
        sliders = {}
        for name, (low, high, unit) in control_ranges().items():
            value = float(np.clip(self.values[name], low, high))
            sliders[name] = ipywidgets.FloatSlider(
                value=value, min=low, max=high, step=(high - low) / 200,
                description=f"{name} ({unit})", continuous_update=False,
                style={"description_width": "initial"},
                layout=ipywidgets.Layout(width="32%"))
        timing = ipywidgets.Label()

        def redraw(_=None):
            result = self.update(**{k: s.value for k, s in sliders.items()})
            with out:
                out.clear_output(wait=True)
                if result["valid"]:
                    display(Image(self.png))
                else:
                    display(self.figure)
            if result["valid"]:
                timing.value = (f"computed in {result['seconds']:.2f} s, drawn in "
                                f"{result['draw_seconds']:.2f} s; max correction "
                                f"{result['max_correction_um']:.1f} um")
            else:
                timing.value = result["error"]

        for s in sliders.values():
            s.observe(redraw, names="value")
        redraw()
        box = ipywidgets.HBox(list(sliders.values()), layout=ipywidgets.Layout(flex_flow="wrap"))
        return ipywidgets.VBox([box, timing, out])
