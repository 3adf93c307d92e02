"""Maps over a workspace section: the corrected values, hinge stresses, PZT stroke needed, the
first natural frequency and the load capacity on a grid of poses through home
(`plot.plot_section_map`).

A grid point is solved where the rigid mechanism reaches it (real rigid IK within the slider
strokes); elsewhere every map holds NaN. The grid is square, n x n, over the plane's two position
coordinates (mm from home) at a fixed orientation, and spans the section's boundary
(`workspace.workspace_section`) by 5 %.
"""

from typing import NamedTuple

import numpy as np

from .. import reference
from ..compliant.equilibrium import solve_inverse, solve_micro
from ..compliant.modes import modes_at
from ..design import Design
from ..kinematics import rigid_ik, stroke_share, within_stroke
from .capacity import critical_load
from .workspace import workspace_section


PLANES = {"xy": (0, 1), "xz": (0, 2), "yz": (1, 2)}


class SectionMap(NamedTuple):
    """Fields over an n x n grid of a workspace section; rows follow the plane's second
    coordinate (index [j, i] is at (axis[i], axis[j]), as `pcolormesh` draws it).

    Attributes:
        plane: "xy", "xz" or "yz".
        axis: (n,) grid coordinates along both of the plane's axes, mm from home.
        boundary: (m, 2) the kinematic section's boundary, mm.
        inside: (n, n) True where the rigid mechanism reaches the point within its strokes.
        hinge_stress: (n, n) peak hinge von Mises stress under the load, MPa (NaN outside).
        correction: (n, n) max |corrected value| over the sliders, mm (`correction_map`; NaN
            outside or where not computed).
        stroke_share: (n, n) largest |e - e_mid| over the struts / half the PZT stroke
            (`stroke_map`; NaN outside or where not computed).
        first_frequency: (n, n) the lowest natural frequency at the equilibrium, Hz
            (`frequency_map`; NaN outside or where not computed).
        result: (n, n) result codes (`solution.Result`), -1 outside.
        converged: Whether every solve inside converged.
        capacity: (n, n) the load capacity, in multiples of the map's load (`capacity_map`;
            NaN outside, where not computed or where no limit lies within its range), or None.
    """

    plane: str
    axis: np.ndarray
    boundary: np.ndarray
    inside: np.ndarray
    hinge_stress: np.ndarray
    correction: np.ndarray
    stroke_share: np.ndarray
    first_frequency: np.ndarray
    result: np.ndarray
    converged: bool
    capacity: np.ndarray | None = None

    def to_dict(self) -> dict:
        """JSON-ready lists, keys with units; NaN (outside, not computed) as None (JSON null),
        which `np.asarray(..., float)` reads back as NaN."""
        def listed(a):
            return [[float(v) if np.isfinite(v) else None for v in row] for row in a]
        return {"plane": self.plane, "axis_mm": self.axis.tolist(),
                "boundary_mm": self.boundary.tolist(), "inside": self.inside.tolist(),
                "hinge_stress_mpa": listed(self.hinge_stress),
                "correction_mm": listed(self.correction),
                "stroke_share": listed(self.stroke_share),
                "first_frequency_hz": listed(self.first_frequency),
                "result": self.result.tolist(),
                "converged": bool(self.converged),
                "capacity_factor": None if self.capacity is None else listed(self.capacity)}


def section_grid(design: Design, plane: str = "xy", n: int = 21, orientation=(0.0, 0.0, 0.0),
                 extent=None):
    """The grid of a section map: (axis (n,) mm, poses (n * n, 6) [mm, rad], boundary (m, 2) mm);
    the grid spans -extent .. extent mm (default: the section's boundary by 5 %; give the same
    extent to compare designs point by point).

    Raises:
        ValueError: an unknown plane or n < 2.
    """
    if plane not in PLANES:
        raise ValueError(f"plane must be one of {sorted(PLANES)}, got {plane!r}")
    if not (isinstance(n, int) and n >= 2):
        raise ValueError(f"n must be an int >= 2, got {n!r}")
    boundary = workspace_section(design, plane, orientation)
    extent = 1.05 * float(np.max(np.abs(boundary))) if extent is None else float(extent)
    axis = np.linspace(-extent, extent, n)
    u, v = np.meshgrid(axis, axis, indexing="xy")
    poses = np.zeros((n * n, 6))
    i, j = PLANES[plane]
    poses[:, i], poses[:, j] = u.ravel(), v.ravel()
    poses[:, 3:] = np.asarray(orientation, np.float64)
    return axis, poses, boundary


def _reachable(design, poses):
    inputs, real = rigid_ik(design, poses)
    inputs = np.asarray(inputs)
    inside = np.all(np.asarray(real) & np.asarray(within_stroke(design, inputs)), axis=1)
    return inputs, inside


def _fill(n, inside, values):
    out = np.full(n * n, np.nan)
    out[inside] = values
    return out.reshape(n, n)


def _section_map(plane, axis, boundary, inside, eq, correction=None, share=None,
                 frequency=None, result=None, converged=None):
    n = axis.shape[0]
    stress = np.max(np.asarray(eq.hinge_stress), axis=(1, 2))
    converged = np.asarray(eq.converged if converged is None else converged)
    codes = np.full(n * n, -1)
    codes[inside] = np.asarray(eq.result if result is None else result)
    blank = np.full((n, n), np.nan)
    keep = lambda v: _fill(n, inside, np.where(converged, v, np.nan))  # noqa: E731
    return SectionMap(plane, axis, boundary, inside.reshape(n, n), keep(stress),
                      blank if correction is None else keep(correction),
                      blank if share is None else keep(share),
                      blank if frequency is None else keep(frequency), codes.reshape(n, n),
                      bool(np.all(converged)))


def correction_map(design: Design, plane: str = "xy", n: int = 21, load=None,
                   orientation=(0.0, 0.0, 0.0), **solve_options) -> SectionMap:
    """The corrected values (compliant inverse minus rigid IK) and hinge stresses over a
    workspace section under a platform load.

    Args:
        design: The mechanism.
        plane, n, orientation: The grid (`section_grid`); orientation [rx, ry, rz] in rad.
        load: Platform wrench [N, N*mm] (`solve_inverse`); zero by default.
        solve_options: `config`, `model` of `solve_inverse`.

    Returns:
        SectionMap with `correction` (mm) and `hinge_stress` (MPa).
    """
    axis, poses, boundary = section_grid(design, plane, n, orientation)
    _, inside = _reachable(design, poses)
    if not inside.any():
        raise ValueError("no point of the grid is reachable: the section is empty")
    eq = solve_inverse(design, poses[inside], load, **solve_options)
    correction = np.max(np.abs(np.asarray(eq.corrected)), axis=1)
    return _section_map(plane, axis, boundary, inside, eq, correction=correction)


def stroke_map(design: Design, plane: str = "xy", n: int = 21, load=None,
               orientation=(0.0, 0.0, 0.0), **solve_options) -> SectionMap:
    """The PZT extensions the micro stage needs with the sliders at rigid IK (`solve_micro`),
    as a share of half the stroke, and the hinge stresses, over a workspace section. Arguments
    as `correction_map`'s.

    Returns:
        SectionMap with `stroke_share` (dimensionless; <= 1 inside the stroke) and
        `hinge_stress` (MPa).
    """
    axis, poses, boundary = section_grid(design, plane, n, orientation)
    inputs, inside = _reachable(design, poses)
    if not inside.any():
        raise ValueError("no point of the grid is reachable: the section is empty")
    eq = solve_micro(design, poses[inside], inputs[inside], load, **solve_options)
    share = np.max(np.asarray(stroke_share(design, eq.extensions)), axis=1)
    return _section_map(plane, axis, boundary, inside, eq, share=share)


def frequency_map(design: Design, plane: str = "xy", n: int = 21, load=None, payload_kg=0.0,
                  orientation=(0.0, 0.0, 0.0), extent=None, **options) -> SectionMap:
    """The first natural frequency over a workspace section: at each grid point the compliant
    inverse under the load (the sliders where they put the loaded platform there), then its
    modes (`modes.modes_at`, sliders clamped), and the hinge stresses. Arguments as
    `correction_map`'s; `payload_kg` a point mass at the platform centre (kg; its weight belongs
    in `load`); `extent` as `section_grid`'s; `options` also `actuator_stiffness`, `slider_kg`
    of `modes_at`.

    Returns:
        SectionMap with `first_frequency` (Hz; the lowest, which is a platform mode for the
        paper's designs) and `hinge_stress` (MPa); `result` the modes' codes (UNSTABLE where
        the tangent is not positive definite).
    """
    modal = {k: options.pop(k) for k in ("actuator_stiffness", "slider_kg") if k in options}
    axis, poses, boundary = section_grid(design, plane, n, orientation, extent)
    _, inside = _reachable(design, poses)
    if not inside.any():
        raise ValueError("no point of the grid is reachable: the section is empty")
    eq = solve_inverse(design, poses[inside], load, **options)
    m = modes_at(design, eq, payload_kg, n_modes=1, **modal)
    return _section_map(plane, axis, boundary, inside, eq,
                        frequency=np.asarray(m.frequencies_hz)[:, 0], result=m.result,
                        converged=m.converged)


def capacity_map(design: Design, plane: str = "xy", n: int = 21, load=None,
                 orientation=(0.0, 0.0, 0.0), extent=None, max_factor: float = 100.0,
                 points: int = 8, rounds: int = 3, **options) -> SectionMap:
    """The load capacity over a workspace section: at each grid point the sliders where the
    compliant inverse puts the platform under one `load` (default the paper's payload,
    `reference.paper_load`), then the load grows until the mechanism loses stability or reaches
    its allowable stress (`capacity.critical_load`, with its `max_factor`, `points`, `rounds`).
    Other arguments as `frequency_map`'s; `options` go to `solve_inverse` (`config`, `model`).

    Returns:
        SectionMap with `capacity` (multiples of `load`; NaN where no limit lies within
        `max_factor`, `result` then NOT_BRACKETED) and `hinge_stress` (MPa, under one `load`);
        `result` the inverse's and the capacity's codes together.
    """
    load = reference.paper_load() if load is None else np.asarray(load, np.float64)
    axis, poses, boundary = section_grid(design, plane, n, orientation, extent)
    _, inside = _reachable(design, poses)
    if not inside.any():
        raise ValueError("no point of the grid is reachable: the section is empty")
    eq = solve_inverse(design, poses[inside], load, **options)
    cap = critical_load(design, np.asarray(eq.inputs), load, max_factor, points, rounds,
                        **options)
    result = np.asarray(eq.result) | np.asarray(cap.result)
    m = _section_map(plane, axis, boundary, inside, eq, result=result)
    return m._replace(capacity=_fill(n, inside, np.where(np.asarray(eq.converged), cap.factor,
                                                         np.nan)))
