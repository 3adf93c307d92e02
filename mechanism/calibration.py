"""Calibration: the as-built machine identified from measured poses (`calibrate`), and which poses
to measure (`calibration_poses`).

The model predicts each sample's pose from its slider inputs under the measurements' load: the
compliant forward solve (`equilibrium.solve_forward`, model "compliant") or rigid FK (`kinematics.
rigid_fk`, "rigid"). The freed parameters (`PARAMETERS`: the as-built error fields of `Design`,
the sliders' directions, the hinge radius and the moduli) are fitted by Levenberg-Marquardt
(optimistix's `LevenbergMarquardt`) to the weighted pose residuals: position differences over
each sample's position noise and the rotation vector of R_model R_measured^T over its rotation
noise; the Jacobian comes from the solves' implicit derivatives. Parameters are scaled by their
tolerance (`PARAMETERS`), so the identification Jacobian J (weighted residuals per scaled
parameter) is dimensionless: its singular values say how well the data determine each direction,
the right singular vectors of (numerically) zero singular values are the parameter combinations
the data cannot identify, and (J^T J)^+ scaled back is the parameters' covariance under the noise.

A predicted unidentifiable set: with both `base_point_errors` and `slider_offsets` freed, the
component of B_i's error along its slider a_i and the slider's offset do the same (the slider
end at input q is B_i + dB_i + (q + o_i) a_i): six combinations, one per limb.
"""

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import geometry
from .design import Design, with_errors, with_leaves
from .equilibrium import solve_forward, solve_inverse
from .kinematics import rigid_fk, rigid_ik, within_stroke
from .measurements import DEFAULT_POSITION_STD, DEFAULT_ROTATION_STD, Measurements
from .newton import SolverConfig
from .solution import Result, describe
from .tolerance import Tolerances, pose_error
from .units import DEG


class Parameter(NamedTuple):
    """A freeable parameter group: the design leaf it moves, its shape, its scale (the tolerance
    it is measured in) and that scale's unit; `relative` scales by the leaf's own value."""

    leaf: str
    shape: tuple
    scale: float
    unit: str
    relative: bool = False


_T = Tolerances()
PARAMETERS = {
    "base_point_errors": Parameter("base_point_errors", (6, 3), _T.attachment, "mm"),
    "platform_point_errors": Parameter("platform_point_errors", (6, 3), _T.attachment, "mm"),
    "limb_length_errors": Parameter("limb_length_errors", (6,), _T.strut_length, "mm"),
    "slider_offsets": Parameter("slider_offsets", (6,), _T.attachment, "mm"),
    "slider_angles": Parameter("slider_angles", (6,), _T.slider_direction, "rad"),
    "slider_tilts": Parameter("slider_tilts", (6,), _T.slider_direction, "rad"),
    "hinge_radius": Parameter("hinge_radius", (), _T.hinge_radius, "mm"),
    "hinge_modulus": Parameter("hinge_material.youngs_modulus", (), _T.youngs_modulus, "MPa",
                               True),
    "strut_modulus": Parameter("strut_material.youngs_modulus", (), _T.youngs_modulus, "MPa",
                               True),
}
"""What `calibrate` can free: name -> `Parameter` (scales: the tolerances of
`tolerance.Tolerances`, the moduli relative)."""

GEOMETRIC = ("base_point_errors", "platform_point_errors", "limb_length_errors",
             "slider_angles", "slider_tilts")
"""The default free set of the rigid model: 54 geometric parameters, all identifiable from poses
spread over the workspace (the slider offsets would duplicate the base points along a_i)."""

COMPLIANT = GEOMETRIC + ("hinge_radius",)
"""The compliant model's default: the geometry and the hinge radius (the hinges' compliance;
their modulus acts nearly as the radius, E r^4 in bending, and is left to the drawing)."""

RIGID_CONFIG = SolverConfig(tol=1e-13, max_iterations=50, max_backtracks=12, refresh="always")
"""Rigid FK's numerics in a calibration: loop closures to 1e-13 mm (the default's 1e-11 mm, over
a measurement noise of 2e-5 mm, would cap a noise-free recovery near 1e-6 of the tolerances)."""
COMPLIANT_CONFIG = SolverConfig(tol=3e-8, refresh="always")
"""The forward solve's numerics in a calibration: full Newton, out-of-balance forces to 3e-8 N
(the default's 1e-7 N is a few hundred times above what Newton reaches in 3-5 steps; below about
1e-8 N round-off stalls it: measured, 1e-9 N converged at 25 % of 20 poses, 3e-8 N at all of 300,
2 and 8 elements per hinge)."""

UNIDENTIFIABLE_RTOL = 1e-8

POLISH_STEPS = 2
"""Gauss-Newton steps after Levenberg-Marquardt (`calibrate`)."""
"""A singular value below this share of the largest marks an unidentifiable direction."""

_AXES = "xyz"


def _component_names(free):
    names = []
    for name in free:
        shape = PARAMETERS[name].shape
        if shape == ():
            names.append(name)
        elif len(shape) == 1:
            names += [f"{name}[{i}]" for i in range(shape[0])]
        else:
            names += [f"{name}[{i}].{_AXES[j]}" for i in range(shape[0]) for j in range(shape[1])]
    return tuple(names)


def _scales(design, free):
    out = []
    for name in free:
        p = PARAMETERS[name]
        base = p.scale * (abs(float(_leaf(design, p.leaf))) if p.relative else 1.0)
        out.append(np.full(int(np.prod(p.shape, dtype=int)), base))
    return np.concatenate(out)


def _leaf(design, path):
    obj = design
    for part in path.split("."):
        obj = getattr(obj, part)
    return jnp.asarray(obj)


def _design_at(start, free, scales, y):
    """The start design (as built) moved by the scaled parameters y (p,)."""
    values, k = {}, 0
    for name in free:
        p = PARAMETERS[name]
        size = int(np.prod(p.shape, dtype=int))
        values[p.leaf] = _leaf(start, p.leaf) + (y[k:k + size] * scales[k:k + size]).reshape(
            p.shape)
        k += size
    return with_leaves(start, values)


def _predict(design, inputs, load, model):
    if model == "rigid":
        return rigid_fk(design, inputs, config=RIGID_CONFIG).pose
    return solve_forward(design, inputs, load, config=COMPLIANT_CONFIG).pose


def _weighted(design, poses, predicted, pos_std, rot_std):
    err = jax.vmap(lambda p, t: pose_error(design, p, t))(predicted, poses)
    return jnp.concatenate([err[:, :3] / pos_std[:, None], err[:, 3:] / rot_std[:, None]],
                           axis=1)


def _residuals(y, args):
    start, free, scales, model, data = args
    design = _design_at(start, free, scales, y)
    predicted = _predict(design, data.inputs, data.load, model)
    return _weighted(design, data.poses, predicted, data.position_std,
                     data.rotation_std).reshape(-1)


class Calibration(NamedTuple):
    """The identified machine and how well the measurements determine it.

    Attributes:
        design: The identified machine (`Design`, as built).
        free: The freed parameter groups (`PARAMETERS` names); `names` their components.
        values: (p,) the identified changes from the starting design, each in its group's unit
            (mm, rad, MPa).
        standard_deviations: (p,) their standard deviations under the measurements' noise
            (NaN in an unidentifiable direction), same units.
        covariance: (p, p) the parameters' covariance, units squared ((J^T J)^+ scaled).
        singular_values: (p,) of the scaled identification Jacobian (dimensionless), descending.
        unidentifiable: Named parameter combinations the data cannot identify (a null space
            basis in reduced echelon form, coefficients in tolerance units), empty if none.
        null_space: (k, p) that basis, in scaled units.
        residuals: (n, 6) model minus measurement at the identified machine [mm, rad]
            (position difference, rotation vector).
        rms_nm, max_nm: position residuals (norm per sample), nm.
        rms_urad, max_urad: rotation residuals (norm per sample), urad.
        converged: Levenberg-Marquardt met its tolerance and every model solve converged.
        result: `solution.Result` bits: MAX_ITERATIONS or NONFINITE where not converged (and
            the model solves' own bits), UNIDENTIFIABLE where `unidentifiable` is not empty.
        iterations: Levenberg-Marquardt steps.
        model: "compliant" or "rigid".
    """

    design: Design
    free: tuple
    names: tuple
    values: np.ndarray
    standard_deviations: np.ndarray
    covariance: np.ndarray
    singular_values: np.ndarray
    unidentifiable: tuple
    null_space: np.ndarray
    residuals: np.ndarray
    rms_nm: float
    max_nm: float
    rms_urad: float
    max_urad: float
    converged: bool
    result: int
    iterations: int
    model: str

    def summary(self) -> str:
        """A few lines: the fit, the residuals, the unidentifiable combinations."""
        lines = [f"calibration ({self.model}, {len(self.names)} parameters): "
                 f"{describe(self.result)}, {self.iterations} steps",
                 f"  residuals: position RMS {self.rms_nm:.3g} nm, max {self.max_nm:.3g} nm; "
                 f"rotation RMS {self.rms_urad:.3g} urad, max {self.max_urad:.3g} urad",
                 f"  singular values {self.singular_values[0]:.3g} .. "
                 f"{self.singular_values[-1]:.3g}"]
        lines += [f"  unidentifiable: {c}" for c in self.unidentifiable]
        return "\n".join(lines)


def _check(design, data, free, model):
    if not isinstance(data, Measurements):
        raise ValueError(f"measurements must be `measurements.Measurements` (load_measurements, "
                         f"measurements.measurements), got {type(data).__name__}")
    unknown = [f for f in free if f not in PARAMETERS]
    if unknown or not free or len(set(free)) != len(free):
        raise ValueError(f"free must name distinct parameter groups of {list(PARAMETERS)}, got "
                         f"{list(free)}")
    if model not in ("compliant", "rigid"):
        raise ValueError(f"model must be 'compliant' or 'rigid', got {model!r}")
    outside = np.flatnonzero(~np.all(np.asarray(within_stroke(design, data.inputs)), axis=1))
    if outside.size:
        raise ValueError(f"measurements: samples {outside.tolist()[:10]} have slider inputs beyond "
                         f"the strokes [{float(design.stroke_min)}, {float(design.stroke_max)}] "
                         "mm")
    real = np.all(np.asarray(rigid_ik(design, data.poses)[1]), axis=1)
    if not np.all(real):
        raise ValueError(f"measurements: poses {np.flatnonzero(~real).tolist()[:10]} are out of "
                         "the design's reach (rigid IK has no real solution)")


@functools.partial(jax.jit, static_argnames=("free", "model", "max_steps"))
def _fit(start, free, scales, model, data, rtol, atol, max_steps):
    import optimistix as optx

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    y0 = jnp.zeros(scales.shape[0])
    args = (start, free, scales, model, data)
    sol = optx.least_squares(_residuals, solver, y0, args, max_steps=max_steps, throw=False)

    def gauss_newton(_, carry):
        y, _ = carry
        jac = jax.jacfwd(_residuals)(y, args)
        step = jnp.linalg.lstsq(jac, _residuals(y, args), rcond=UNIDENTIFIABLE_RTOL)[0]
        return y - step, jac

    # Gauss-Newton polish (minimum-norm steps, unidentifiable directions left alone): LM stops
    # where its steps fall below rtol, measured up to 4e-8 of the tolerances short of the root on
    # noise-free data; two full steps from there reach round-off. The last Jacobian, one step
    # before the end, serves the covariance (one compile for all: the solves dominate it).
    jac0 = jnp.zeros((data.inputs.shape[0] * 6, y0.shape[0]))
    y, jac = jax.lax.fori_loop(0, POLISH_STEPS, gauss_newton, (sol.value, jac0))
    return y, sol.result == optx.RESULTS.successful, sol.stats["num_steps"], jac


def calibrate(design: Design, measurements: Measurements, free=None, model: str = "compliant",
              rtol: float = 1e-10, atol: float = 1e-10, max_steps: int = 100) -> Calibration:
    """Identifies the machine that made `measurements`, starting from `design` (the drawing, or
    an earlier calibration).

    Args:
        design: The starting machine; its mesh (elements per hinge) is the model's.
        measurements: `measurements.Measurements` (`load_measurements`).
        free: Parameter groups to fit (`PARAMETERS` names); default `COMPLIANT` for the
            compliant model, `GEOMETRIC` for the rigid one.
        model: "compliant" (the forward solve under the measurements' load) or "rigid" (rigid
            FK: the machine without its compliance, as a kinematic calibration fits it).
        rtol, atol: Levenberg-Marquardt's tolerances on the scaled parameters and the weighted
            residuals (optimistix's Cauchy termination).
        max_steps: Levenberg-Marquardt's step cap.

    Returns:
        `Calibration`.

    Raises:
        ValueError: measurements of the wrong type, unknown parameter groups, slider inputs
            beyond the strokes or poses out of reach (named samples).
    """
    free = tuple(free) if free is not None else (COMPLIANT if model == "compliant"
                                                 else GEOMETRIC)
    _check(design, measurements, free, model)
    start = with_errors(design)
    scales = _scales(start, free)
    data = Measurements(*(jnp.asarray(x, jnp.float64) for x in measurements))
    y, ok, steps, jac = _fit(start, free, jnp.asarray(scales), model, data, rtol, atol,
                             max_steps)
    y, jac = np.asarray(y), np.asarray(jac)
    identified = _design_at(start, free, scales, jnp.asarray(y))
    return _report(identified, free, scales, y, jac, measurements, model, bool(ok), int(steps))


def _report(design, free, scales, y, jac, data, model, ok, steps):
    if model == "rigid":
        fk = rigid_fk(design, data.inputs, config=RIGID_CONFIG)
        predicted, converged, bits = fk.pose, np.asarray(fk.converged), np.asarray(fk.result)
    else:
        eq = solve_forward(design, data.inputs, data.load, config=COMPLIANT_CONFIG)
        predicted, converged, bits = eq.pose, np.asarray(eq.converged), np.asarray(eq.result)
    residuals = np.asarray(jax.vmap(lambda p, t: pose_error(design, p, t))(
        jnp.asarray(predicted), jnp.asarray(data.poses)))
    position = np.linalg.norm(residuals[:, :3], axis=1) * 1e6
    rotation = np.linalg.norm(residuals[:, 3:], axis=1) * 1e6
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    null = s < UNIDENTIFIABLE_RTOL * s[0]
    basis = _echelon(vt[null]) if np.any(null) else np.zeros((0, y.size))
    names = _component_names(free)
    kept = ~null
    cov_y = (vt[kept].T / s[kept] ** 2) @ vt[kept]
    covariance = cov_y * scales[:, None] * scales[None, :]
    std = np.sqrt(np.diag(covariance))
    if np.any(null):
        std = np.where(np.abs(basis).max(axis=0) > 1e-9, np.nan, std)
    result = 0 if ok else int(Result.MAX_ITERATIONS)
    result |= int(np.bitwise_or.reduce(bits)) if bits.size else 0
    if not np.all(np.isfinite(residuals)):
        result |= int(Result.NONFINITE)
    if np.any(null):
        result |= int(Result.UNIDENTIFIABLE)
    return Calibration(design, free, names, y * scales, std, covariance, s,
                       tuple(_combination(row, names) for row in basis), basis, residuals,
                       float(np.sqrt(np.mean(position**2))), float(position.max()),
                       float(np.sqrt(np.mean(rotation**2))), float(rotation.max()),
                       bool(ok and np.all(converged) and np.all(np.isfinite(residuals))),
                       result, steps, model)


def _echelon(rows, tol=1e-9):
    """A basis of the row space of `rows` (k, p) in reduced row echelon form (partial pivoting):
    each row has 1 at its own pivot parameter and 0 at the others' (a readable basis)."""
    a = np.array(rows, dtype=np.float64)
    k, p = a.shape
    row = 0
    for col in range(p):
        if row == k:
            break
        pivot = row + int(np.argmax(np.abs(a[row:, col])))
        if abs(a[pivot, col]) < tol:
            continue
        a[[row, pivot]] = a[[pivot, row]]
        a[row] /= a[row, col]
        for r in range(k):
            if r != row:
                a[r] -= a[r, col] * a[row]
        row += 1
    a[np.abs(a) < tol] = 0.0
    return a[:row]


def _combination(row, names):
    terms = [f"{c:+.3g} {n}" for c, n in zip(row, names, strict=True) if c != 0.0]
    return " ".join(terms) + " (tolerance units)"


def null_space_of_offsets(design: Design, free) -> np.ndarray:
    """The unidentifiable combinations known in closed form for the parameter groups `free` on
    `design`, (k, p) rows in scaled units: where `base_point_errors` and `slider_offsets` are both
    freed, for each limb i the slider offset o_i against B_i's error along a_i (the slider end
    is B_i + dB_i + (q + o_i) a_i: dB_i = -t a_i with o_i = t moves nothing). Empty otherwise."""
    names = _component_names(free)
    if not {"base_point_errors", "slider_offsets"} <= set(free):
        return np.zeros((0, len(names)))
    scales = _scales(design, free)
    a = np.asarray(geometry.slider_directions(design))
    rows = []
    for i in range(6):
        v = np.zeros(len(names))
        v[names.index(f"slider_offsets[{i}]")] = 1.0
        for j in range(3):
            v[names.index(f"base_point_errors[{i}].{_AXES[j]}")] = -a[i, j]
        rows.append(v / scales)
    return np.array(rows)


class PoseSelection(NamedTuple):
    """Poses chosen for a calibration (`calibration_poses`).

    Attributes:
        poses: (n, 6) [mm, rad]; inputs: (n, 6) mm (the starting design's inverse there, under
            the load: what to command).
        index: (n,) their rows among the candidates.
        log_det: log det of J^T J of the chosen poses' scaled Jacobian (D-optimality), with the
            regularisation of unidentifiable directions.
        min_singular_value: its smallest nonzero singular value (the other usual index).
    """

    poses: np.ndarray
    inputs: np.ndarray
    index: np.ndarray
    log_det: float
    min_singular_value: float


@functools.partial(jax.jit, static_argnames=("free", "model"))
def _rows(start, free, scales, model, data):
    """The scaled Jacobian of each sample's weighted residual (n, 6, p)."""
    jac = jax.jacfwd(_residuals)(jnp.zeros(scales.shape[0]), (start, free, scales, model, data))
    return jac.reshape(data.inputs.shape[0], 6, -1)


def identification_rows(design: Design, poses, load=None, free=None, model="compliant",
                        position_std=DEFAULT_POSITION_STD,
                        rotation_std=DEFAULT_ROTATION_STD):
    """Each pose's rows of the scaled identification Jacobian (n, 6, p) at `design` (as
    `calibrate` linearises it, the poses' inputs the design's inverse under `load`), and those
    inputs (n, 6) mm."""
    free = tuple(free) if free is not None else (COMPLIANT if model == "compliant"
                                                 else GEOMETRIC)
    poses = np.asarray(poses, np.float64).reshape(-1, 6)
    load = np.zeros(6) if load is None else np.asarray(load, np.float64)
    if model == "rigid":
        inputs = np.asarray(rigid_ik(design, poses)[0])
    else:
        eq = solve_inverse(design, poses, load)
        if not np.all(np.asarray(eq.converged)):
            raise ValueError(f"the inverse did not converge at candidate poses "
                             f"{np.flatnonzero(~np.asarray(eq.converged)).tolist()[:10]}")
        inputs = np.asarray(eq.inputs)
    start = with_errors(design)
    n = poses.shape[0]
    data = Measurements(jnp.asarray(inputs), jnp.asarray(poses), jnp.asarray(load),
                        jnp.full(n, position_std), jnp.full(n, rotation_std))
    scales = jnp.asarray(_scales(start, free))
    return np.asarray(_rows(start, free, scales, model, data)), inputs


def calibration_poses(design: Design, n: int, candidates=None, load=None, free=None,
                      model: str = "compliant", seed=0) -> PoseSelection:
    """Picks `n` poses among `candidates` that maximise the D-optimality index, log det J^T J of
    the chosen poses' scaled identification Jacobian (`identification_rows`): greedily, one pose
    at a time, each the one that raises det most (a rank-6 update), from a small ridge
    (1e-9 of the mean information per pose) that keeps unidentifiable directions out of the way.

    Args:
        design: The machine as known (the drawing).
        n: Poses to pick (n >= 1; ten or more for the 55 default parameters: 6 rows each).
        candidates: (m, 6) poses [mm, rad], m >= n; default 20 n random poses within the
            strokes, +-2 mm and +-1 deg about home (`workspace.random_poses`, `seed`).
        load, free, model: As `calibrate` will use them.

    Raises:
        ValueError: n < 1 or more poses asked than candidates.
    """
    from .workspace import random_poses

    n = int(n)
    if candidates is None:
        candidates = random_poses(design, 20 * max(n, 1), seed, max_translation=2.0,
                                  max_rotation=1.0 * DEG)
    candidates = np.asarray(candidates, np.float64).reshape(-1, 6)
    if n < 1 or n > candidates.shape[0]:
        raise ValueError(f"n must lie in 1 .. {candidates.shape[0]} (the candidates), got {n}")
    rows, inputs = identification_rows(design, candidates, load, free, model)
    info = np.einsum("kip,kiq->kpq", rows, rows)
    ridge = 1e-9 * np.trace(info.mean(axis=0)) / rows.shape[2]
    a = ridge * np.eye(rows.shape[2])
    chosen = []
    for _ in range(n):
        inv = np.linalg.inv(a)
        gain = np.array([np.linalg.slogdet(np.eye(6) + r @ inv @ r.T)[1] for r in rows])
        gain[chosen] = -np.inf
        k = int(np.argmax(gain))
        chosen.append(k)
        a = a + info[k]
    index = np.array(chosen)
    total = info[index].sum(axis=0)
    sv = np.linalg.svd(np.concatenate(rows[index]), compute_uv=False)
    return PoseSelection(candidates[index], inputs[index], index,
                         float(np.linalg.slogdet(total + ridge * np.eye(total.shape[0]))[1]),
                         float(sv[sv > UNIDENTIFIABLE_RTOL * sv[0]].min()))
