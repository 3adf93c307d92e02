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

from .. import geometry
from ..beams.beam import BeamModel
from ..compliant.equilibrium import solve_forward, solve_inverse
from ..core import batching
from ..core.newton import SolverConfig
from ..core.rotation import euler_to_matrix, exp_so3, matrix_to_euler
from ..core.solution import Result, describe
from ..core.units import DEG
from ..design import Design, drawing as drawn, with_errors, with_leaves
from ..kinematics import rigid_fk, rigid_ik, within_stroke
from .measurements import DEFAULT_POSITION_STD, DEFAULT_ROTATION_STD, Measurements
from .tolerance import Tolerances, pose_error


class Parameter(NamedTuple):
    """A freeable parameter group: the design leaf it moves (None: a bench frame, `FRAMES`), its
    shape, its scale (the tolerance it is measured in: a number, or one per component) and that
    scale's unit; `relative` scales by the leaf's own value; `prior`, where given, the standard
    deviation of a Gaussian prior on each component, in scales (None: none, a flat prior)."""

    leaf: str | None
    shape: tuple
    scale: object
    unit: str
    relative: bool = False
    prior: float | None = None


_T = Tolerances()
STRUT_STIFFNESS_SCALE = 0.05
"""The struts' relative axial stiffness errors' scale: the solid study found the limb 7 % softer
axially than the beams (`experiments.solid_hinge`)."""
FRAME_SCALE = (0.1, 0.1, 0.1, 1e-3, 1e-3, 1e-3)
"""A bench frame's scale [mm, mm, mm, rad, rad, rad]: an instrument set up to 0.1 mm and 1 mrad."""
COMPLIANCE_PRIOR = 3.0
"""The per-hinge and per-strut compliance groups' Gaussian prior, in scales (3 tolerances: each
hinge's radius within some 15 um, each strut's stiffness within 15 %, with the model-form
difference they absorb beside the build's). Under a dead load a common change of every hinge's
and strut's compliance sags the platform nearly alike at every pose, which the metrology frame's
translation also does: a weakly determined direction (measured: the least scaled singular value
0.16 against 3e5 on 40 poses of (b)), along which a flat prior let Levenberg-Marquardt creep to
strut stiffness errors of -45 % in 100 steps without converging."""

FRAME_COMPONENTS = ("x", "y", "z", "rx", "ry", "rz")
"""A bench frame's components: its translation (mm) and rotation vector (rad)."""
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
    "hinge_radii": Parameter("hinge_radius_errors", (6, 2), _T.hinge_radius, "mm",
                             prior=COMPLIANCE_PRIOR),
    "strut_stiffness": Parameter("strut_stiffness_errors", (6,), STRUT_STIFFNESS_SCALE, "1",
                                 prior=COMPLIANCE_PRIOR),
    "metrology_frame": Parameter(None, (6,), FRAME_SCALE, "mm, rad"),
    "target_frame": Parameter(None, (6,), FRAME_SCALE, "mm, rad"),
}
"""What `calibrate` can free: name -> `Parameter` (scales: the tolerances of
`tolerance.Tolerances`, the moduli relative). Per-hinge and per-limb compliance: "hinge_radii"
(each hinge's radius error, `Design.hinge_radius_errors`) and "strut_stiffness" (each strut's
relative axial stiffness error). The bench frames (`FRAMES`): "metrology_frame", where the
instrument sits against the base, and "target_frame", where the measured point and axes sit on
the platform (`measured_poses`)."""

FRAMES = ("metrology_frame", "target_frame")
"""The bench's frames among `PARAMETERS`: [translation mm, rotation vector rad] each."""

GEOMETRIC = ("base_point_errors", "platform_point_errors", "limb_length_errors",
             "slider_angles", "slider_tilts")
"""The default free set of the rigid model: 54 geometric parameters, all identifiable from poses
spread over the workspace (the slider offsets would duplicate the base points along a_i)."""

COMPLIANT = GEOMETRIC + ("hinge_radius",)
"""The compliant model's default: the geometry and the hinge radius (the hinges' compliance;
their modulus acts nearly as the radius, E r^4 in bending, and is left to the drawing)."""

BENCH = GEOMETRIC + ("hinge_radii", "strut_stiffness") + FRAMES
"""A bench's full set: the geometry, each hinge's radius and each strut's axial stiffness, and
both bench frames (84 parameters, 12 of them fixed by the frames' gauge: `frame_null_space`)."""

RIGID_CONFIG = SolverConfig(tol=1e-13, max_iterations=50, max_backtracks=12, refresh="always")
"""Rigid FK's numerics in a calibration: loop closures to 1e-13 mm (the default's 1e-11 mm, over
a measurement noise of 2e-5 mm, would cap a noise-free recovery near 1e-6 of the tolerances)."""
COMPLIANT_CONFIG = SolverConfig(tol=3e-8, refresh="always")
"""The forward solve's numerics in a calibration: full Newton, out-of-balance forces to 3e-8 N
(the default's 1e-7 N is a few hundred times above what Newton reaches in 3-5 steps; below about
1e-8 N round-off stalls it: measured, 1e-9 N converged at 25 % of 20 poses, 3e-8 N at all of 300,
2 and 8 elements per hinge)."""

EULER_BERNOULLI_CONFIG = SolverConfig(tol=1e-7, refresh="always")
"""The forward solve's numerics in a calibration with shear-rigid elements (`BeamModel(shear=
False)`): their round-off floor lies above 3e-8 N at some poses (measured: 5.9e-8 N after 40
iterations at 1 of 40 poses of (b), 8 elements per hinge; the fit's solves at 2 failed too)."""

UNIDENTIFIABLE_RTOL = 1e-8

"""A singular value below this share of the largest marks an unidentifiable direction."""

POLISH_STEPS = 4
"""Gauss-Newton steps after Levenberg-Marquardt (`calibrate`)."""
POLISH_TOL = 1e-3
"""A fit converged where Levenberg-Marquardt met its tolerance or the last Gauss-Newton step of
the polish would lower chi^2 (the sum of the squared weighted residuals, in noise units) by at
most this: a stationary point to far below the Delta chi^2 = 1 of one standard deviation. LM's
own test on the parameters creeps along weakly determined directions, and the model's solves
(to 3e-8 N) leave the residuals a noise of their own (measured: 100 LM steps on 30 poses of an
OpenSees bench, 84 parameters, then Gauss-Newton steps of 1e-7 to 3e-6 of the tolerances with
chi^2 = 121.790491 +- 2e-6)."""

_AXES = "xyz"


def component_names(free) -> tuple:
    """The names of the components of the parameter groups `free`, in the order of the fit's
    vector ("base_point_errors[0].x", "hinge_radii[3].platform", "metrology_frame.rz")."""
    names = []
    for name in free:
        shape = PARAMETERS[name].shape
        if name in FRAMES:
            names += [f"{name}.{c}" for c in FRAME_COMPONENTS]
        elif shape == ():
            names.append(name)
        elif len(shape) == 1:
            names += [f"{name}[{i}]" for i in range(shape[0])]
        elif name == "hinge_radii":
            names += [f"{name}[{i}].{end}" for i in range(shape[0])
                      for end in ("slider", "platform")]
        else:
            names += [f"{name}[{i}].{_AXES[j]}" for i in range(shape[0]) for j in range(shape[1])]
    return tuple(names)


def _scales(design, free):
    out = []
    for name in free:
        p = PARAMETERS[name]
        base = np.asarray(p.scale, np.float64) * (abs(float(_leaf(design, p.leaf)))
                                                  if p.relative else 1.0)
        out.append(np.broadcast_to(base, p.shape).reshape(-1).copy())
    return np.concatenate(out)


def _leaf(design, path):
    obj = design
    for part in path.split("."):
        obj = getattr(obj, part)
    return jnp.asarray(obj)


def _groups(free, scales, y):
    """Each freed group's change (its shape, its unit) from the scaled parameters y (p,)."""
    out, k = {}, 0
    for name in free:
        p = PARAMETERS[name]
        size = int(np.prod(p.shape, dtype=int))
        out[name] = (y[k:k + size] * scales[k:k + size]).reshape(p.shape)
        k += size
    return out


def _design_at(start, free, scales, y):
    """The start design (as built) moved by the scaled parameters y (p,)."""
    moved = _groups(free, scales, y)
    return with_leaves(start, {PARAMETERS[n].leaf: _leaf(start, PARAMETERS[n].leaf) + v
                               for n, v in moved.items() if PARAMETERS[n].leaf is not None})


def _frames_at(free, scales, y):
    """(metrology, target) frames (6,) each, None where not freed."""
    moved = _groups(free, scales, y)
    return moved.get("metrology_frame"), moved.get("target_frame")


def measured_poses(poses, metrology=None, target=None):
    """What a bench reports for platform poses (n, 6) [mm from the drawing's home, rad]: the pose
    of the target frame (`target`: translation t_T mm and rotation vector w_T rad in the platform
    frame) seen from the metrology frame (`metrology`: t_M, w_M in the base frame, about the
    drawing's home centre): position R_M (c + R_p t_T) + t_M and rotation R_M R_p R_T, with c
    the platform centre from home and R = exp(w). None is the identity (the drawing's frames)."""
    if metrology is None and target is None:
        return poses
    metrology = jnp.zeros(6) if metrology is None else metrology
    target = jnp.zeros(6) if target is None else target
    r_m, r_t = exp_so3(metrology[3:]), exp_so3(target[3:])

    def one(pose):
        r = euler_to_matrix(pose[3:])
        centre = r_m @ (pose[:3] + r @ target[:3]) + metrology[:3]
        return jnp.concatenate([centre, matrix_to_euler(r_m @ r @ r_t)])

    return jax.vmap(one)(poses)


def _config(beam_model):
    return COMPLIANT_CONFIG if beam_model.shear else EULER_BERNOULLI_CONFIG


def _predict(design, inputs, load, model, beam_model=BeamModel()):
    """The model's poses at `inputs`, NaN where its solve did not converge (so that a fit's
    trial step into a machine the solves cannot reach is refused, not taken for a flat
    minimum: a solve that did not converge has zero derivatives)."""
    if model == "rigid":
        solved = rigid_fk(design, inputs, config=RIGID_CONFIG)
    else:
        solved = solve_forward(design, inputs, load, config=_config(beam_model),
                               model=beam_model)
    return jnp.where(solved.converged[..., None], solved.pose, jnp.nan)


def _weighted(design, poses, predicted, pos_std, rot_std):
    err = jax.vmap(lambda p, t: pose_error(design, p, t))(predicted, poses)
    return jnp.concatenate([err[:, :3] / pos_std[:, None], err[:, 3:] / rot_std[:, None]],
                           axis=1)


def _residuals(z, args):
    start, free, scales, model, beam_model, data, basis = args
    y = z if basis is None else basis @ z
    design = _design_at(start, free, scales, y)
    predicted = measured_poses(_predict(design, data.inputs, data.load, model, beam_model),
                               *_frames_at(free, scales, y))
    return _weighted(design, data.poses, predicted, data.position_std,
                     data.rotation_std).reshape(-1)


def _prior_weights(free) -> np.ndarray:
    """(p,) 1 / prior standard deviation per scaled parameter, 0 where flat."""
    out = []
    for name in free:
        p = PARAMETERS[name]
        out.append(np.full(int(np.prod(p.shape, dtype=int)),
                           0.0 if p.prior is None else 1.0 / p.prior))
    return np.concatenate(out)


def _objective(z, args):
    """The weighted residuals and, where a group has a prior, its components over their prior
    standard deviations (a MAP fit: chi^2 plus the prior's)."""
    start, free, scales, model, beam_model, data, basis = args
    weights = _prior_weights(free)
    data_part = _residuals(z, args)
    if not np.any(weights):
        return data_part
    y = z if basis is None else basis @ z
    keep = np.flatnonzero(weights)
    return jnp.concatenate([data_part, y[keep] * weights[keep]])


class Calibration(NamedTuple):
    """The identified machine and how well the measurements determine it.

    Attributes:
        design: The identified machine (`Design`, as built).
        free: The freed parameter groups (`PARAMETERS` names); `names` their components.
        values: (p,) the identified changes from the starting design, each in its group's unit
            (mm, rad, MPa).
        standard_deviations: (p,) their standard deviations under the measurements' noise
            (NaN in an unidentifiable direction), same units.
        covariance: (p, p) the parameters' covariance, units squared ((J^T J)^+ scaled; with the
            priors of `PARAMETERS` in J, the posterior's).
        singular_values: (p,) of the scaled identification Jacobian (dimensionless), descending.
        unidentifiable: Named parameter combinations the data cannot identify (a null space
            basis in reduced echelon form, coefficients in tolerance units), empty if none.
        null_space: (k, p) that basis, in scaled units.
        residuals: (n, 6) model minus measurement at the identified machine [mm, rad]
            (position difference, rotation vector).
        rms_nm, max_nm: position residuals (norm per sample), nm.
        rms_urad, max_urad: rotation residuals (norm per sample), urad.
        converged: the fit converged (Levenberg-Marquardt met its tolerance, or the last
            Gauss-Newton step of the polish was within `POLISH_TOL`) and every model solve did.
        result: `solution.Result` bits: MAX_ITERATIONS or NONFINITE where not converged (and
            the model solves' own bits), UNIDENTIFIABLE where `unidentifiable` is not empty.
        iterations: Levenberg-Marquardt steps.
        model: "compliant" or "rigid".
        beam_model: The element theory fitted (`BeamModel`; the compliant model's).
        metrology_frame, target_frame: (6,) the identified bench frames [mm, rad]
            (`measured_poses`), zero where not freed.
        gauge: Named parameter combinations held at zero by convention (`frame_null_space`:
            what the bench frames cannot tell from the base and platform points), empty if none;
            `values` and `standard_deviations` are those of the fit with the gauge fixed.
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
    beam_model: BeamModel = BeamModel()
    metrology_frame: np.ndarray = np.zeros(6)
    target_frame: np.ndarray = np.zeros(6)
    gauge: tuple = ()

    def predict(self, inputs, load=None):
        """The bench's reading (n, 6) [mm, rad] at slider inputs (n, 6) mm under `load` (N, N*mm;
        default zero): the identified machine's pose seen through the identified frames."""
        inputs = jnp.asarray(inputs, jnp.float64).reshape(-1, 6)
        load = jnp.zeros(6) if load is None else jnp.asarray(load, jnp.float64)
        free = tuple(f for f in FRAMES if f in self.free)
        frames = [jnp.asarray(self.metrology_frame) if "metrology_frame" in free else None,
                  jnp.asarray(self.target_frame) if "target_frame" in free else None]
        return np.asarray(measured_poses(_predict(self.design, inputs, load, self.model,
                                                  self.beam_model), *frames))

    def summary(self) -> str:
        """A few lines: the fit, the residuals, the unidentifiable combinations."""
        lines = [f"calibration ({self.model}, {len(self.names)} parameters): "
                 f"{describe(self.result)}, {self.iterations} steps",
                 f"  residuals: position RMS {self.rms_nm:.3g} nm, max {self.max_nm:.3g} nm; "
                 f"rotation RMS {self.rms_urad:.3g} urad, max {self.max_urad:.3g} urad",
                 f"  singular values {self.singular_values[0]:.3g} .. "
                 f"{self.singular_values[-1]:.3g}"]
        lines += [f"  unidentifiable: {c}" for c in self.unidentifiable]
        lines += [f"  gauge (held at zero): {c}" for c in self.gauge]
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


@functools.partial(batching.jit, static_argnames=("free", "model", "beam_model", "max_steps"))
def _fit(start, free, scales, model, beam_model, data, basis, rtol, atol, max_steps):
    import optimistix as optx

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)
    z0 = jnp.zeros(scales.shape[0] if basis is None else basis.shape[1])
    args = (start, free, scales, model, beam_model, data, basis)
    sol = optx.least_squares(_objective, solver, z0, args, max_steps=max_steps, throw=False)

    def gauss_newton(_, carry):
        z, _, _ = carry
        jac = jax.jacfwd(_objective)(z, args)
        r = _objective(z, args)
        step = jnp.linalg.lstsq(jac, r, rcond=UNIDENTIFIABLE_RTOL)[0]
        trial = _objective(z - step, args)
        better = jnp.sum(trial ** 2) <= jnp.sum(r ** 2)     # False where NaN: a failed solve
        # chi^2's predicted decrease: small at a minimum, whether the step (at round-off) is
        # kept or not; large where it was refused away from one
        return jnp.where(better, z - step, z), jac, jnp.sum((jac @ step) ** 2)

    # Gauss-Newton polish (minimum-norm steps, unidentifiable directions left alone): LM stops
    # where its steps fall below rtol, measured up to 4e-8 of the tolerances short of the root on
    # noise-free data; two full steps from there reach round-off. A step is kept only where it
    # lowers chi^2: from a point LM left short of the minimum a full step along a weakly
    # determined direction can leave the machines the solves reach (measured: a 15 mm RMS
    # residual after the polish of a 100-step LM on an OpenSees bench of (b), hinge radii moved
    # by -0.9 mm). The last Jacobian, one step before the end, serves the covariance (one
    # compile for all: the solves dominate it).
    jac0 = jnp.zeros((_objective(z0, args).shape[0], z0.shape[0]))
    z, jac, last = jax.lax.fori_loop(0, POLISH_STEPS, gauss_newton,
                                     (sol.value, jac0, jnp.float64(jnp.inf)))
    ok = (sol.result == optx.RESULTS.successful) | (last <= POLISH_TOL)
    return z, ok, sol.stats["num_steps"], jac


def _gauge_basis(design, free):
    """(frame null space rows (k, p), orthonormal basis (p, p - k) of their complement, or None
    where k = 0) in scaled units."""
    rows = frame_null_space(design, free)
    if rows.shape[0] == 0:
        return rows, None
    _, _, vt = np.linalg.svd(rows / np.linalg.norm(rows, axis=1, keepdims=True))
    return rows, vt[rows.shape[0]:].T


def calibrate(design: Design, measurements: Measurements, free=None, model: str = "compliant",
              rtol: float = 1e-10, atol: float = 1e-10, max_steps: int = 100,
              beam_model: BeamModel = BeamModel()) -> Calibration:
    """Identifies the machine that made `measurements`, starting from `design` (the drawing, or
    an earlier calibration).

    Args:
        design: The starting machine; its mesh (elements per hinge) is the model's.
        measurements: `measurements.Measurements` (`load_measurements`).
        free: Parameter groups to fit (`PARAMETERS` names); default `COMPLIANT` for the
            compliant model, `GEOMETRIC` for the rigid one; `BENCH` for every hinge's and
            strut's compliance and the bench frames, `select_model` to choose by held-out
            prediction. Where the bench frames are freed with the base or platform points, the
            combinations of `frame_null_space` are held at zero (`Calibration.gauge`).
        model: "compliant" (the forward solve under the measurements' load) or "rigid" (rigid
            FK: the machine without its compliance, as a kinematic calibration fits it).
        rtol, atol: Levenberg-Marquardt's tolerances on the scaled parameters and the weighted
            residuals (optimistix's Cauchy termination).
        max_steps: Levenberg-Marquardt's step cap.
        beam_model: The element theory of the compliant model (`BeamModel`: Timoshenko by
            default; `BeamModel(shear=False)` Euler-Bernoulli).

    Returns:
        `Calibration`.

    Raises:
        ValueError: measurements of the wrong type, unknown parameter groups, slider inputs
            beyond the strokes or poses out of reach (named samples), fewer residuals than
            parameters.
    """
    free = tuple(free) if free is not None else (COMPLIANT if model == "compliant"
                                                 else GEOMETRIC)
    _check(design, measurements, free, model)
    if not isinstance(beam_model, BeamModel):
        raise ValueError(f"beam_model must be a mechanism.BeamModel, got {beam_model!r}")
    start = with_errors(design)
    scales = _scales(start, free)
    gauge_rows, basis = _gauge_basis(start, free)
    n_free = scales.size - gauge_rows.shape[0]
    if 6 * measurements.n_samples < n_free:
        raise ValueError(f"calibrate: {measurements.n_samples} samples give "
                         f"{6 * measurements.n_samples} residuals for {n_free} free parameters "
                         f"({', '.join(free)}): measure at least {-(-n_free // 6)} poses")
    data = Measurements(*(jnp.asarray(x, jnp.float64) for x in measurements))
    z, ok, steps, jac = _fit(start, free, jnp.asarray(scales), model, beam_model, data,
                             None if basis is None else jnp.asarray(basis), rtol, atol,
                             max_steps)
    z, jac = np.asarray(z), np.asarray(jac)
    y = z if basis is None else basis @ z
    identified = _design_at(start, free, scales, jnp.asarray(y))
    return _report(identified, free, scales, y, jac, basis, gauge_rows, measurements, model,
                   beam_model, bool(ok), int(steps))


def _report(design, free, scales, y, jac, basis, gauge_rows, data, model, beam_model, ok,
            steps):
    frames = [None if f is None else jnp.asarray(f)
              for f in _frames_at(free, scales, jnp.asarray(y))]
    if model == "rigid":
        fk = rigid_fk(design, data.inputs, config=RIGID_CONFIG)
        predicted, converged, bits = fk.pose, np.asarray(fk.converged), np.asarray(fk.result)
    else:
        eq = solve_forward(design, data.inputs, data.load, config=_config(beam_model),
                           model=beam_model)
        predicted, converged, bits = eq.pose, np.asarray(eq.converged), np.asarray(eq.result)
    predicted = measured_poses(jnp.asarray(predicted), *frames)
    residuals = np.asarray(jax.vmap(lambda p, t: pose_error(design, p, t))(
        predicted, jnp.asarray(data.poses)))
    position = np.linalg.norm(residuals[:, :3], axis=1) * 1e6
    rotation = np.linalg.norm(residuals[:, 3:], axis=1) * 1e6
    rows = 6 * np.asarray(data.inputs).shape[0]        # the data's; the prior's below them
    _, s, vt = np.linalg.svd(jac[:rows], full_matrices=False)
    if basis is not None:
        vt = vt @ basis.T                         # the reduced directions in the full parameters
    null = s < UNIDENTIFIABLE_RTOL * s[0]
    basis_null = _echelon(vt[null]) if np.any(null) else np.zeros((0, y.size))
    names = component_names(free)
    if jac.shape[0] > rows:                       # a prior: the posterior covariance
        _, s_all, vt_all = np.linalg.svd(jac, full_matrices=False)
        if basis is not None:
            vt_all = vt_all @ basis.T
    else:
        s_all, vt_all = s, vt
    kept = s_all >= UNIDENTIFIABLE_RTOL * s_all[0]
    cov_y = (vt_all[kept].T / s_all[kept] ** 2) @ vt_all[kept]
    covariance = cov_y * scales[:, None] * scales[None, :]
    std = np.sqrt(np.maximum(np.diag(covariance), 0.0))
    if np.any(null):
        std = np.where(np.abs(basis_null).max(axis=0) > 1e-9, np.nan, std)
    result = 0 if ok else int(Result.MAX_ITERATIONS)
    result |= int(np.bitwise_or.reduce(bits)) if bits.size else 0
    if not np.all(np.isfinite(residuals)):
        result |= int(Result.NONFINITE)
    if np.any(null):
        result |= int(Result.UNIDENTIFIABLE)
    metrology, target = (np.zeros(6) if f is None else np.asarray(f) for f in frames)
    gauge = tuple(_combination(row, names) for row in _echelon(gauge_rows)) \
        if gauge_rows.shape[0] else ()
    return Calibration(design, free, names, y * scales, std, covariance, s,
                       tuple(_combination(row, names) for row in basis_null), basis_null,
                       residuals,
                       float(np.sqrt(np.mean(position**2))), float(position.max()),
                       float(np.sqrt(np.mean(rotation**2))), float(rotation.max()),
                       bool(ok and np.all(converged) and np.all(np.isfinite(residuals))),
                       result, steps, model, beam_model, metrology, target, gauge)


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
    names = component_names(free)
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


def frame_null_space(design: Design, free) -> np.ndarray:
    """The combinations the bench frames cannot tell from the machine's points, in closed form,
    (k, p) rows in scaled units (`free`'s components), for the groups `free` on `design`:

    - a common translation t of the base points, against the metrology frame's translation -t
      (the platform moves by t; the instrument with it): 3 rows, with "base_point_errors" and
      "metrology_frame";
    - a common rotation w of the base about the drawing's home centre c0 (dB_i = w x (B_i - c0),
      each slider direction turned by w: its angle and tilt), against the metrology frame's
      rotation -w: 3 rows, with those and "slider_angles", "slider_tilts";
    - a common translation u of the platform points (platform frame), against the target
      frame's translation u (the centre the pose names moves by -R u): 3 rows, with
      "platform_point_errors" and "target_frame";
    - a common rotation w of the platform points, dM_i = w x M_i, against the target frame's
      rotation w: 3 rows.

    Exact for rigid kinematics, to first order; under a load the compliant model tells them
    apart only through the load's direction and arm against the machine (tilting the base by
    1 mrad turns the 27 N load by 1 mrad: a 0.03 N change), far below a bench's noise. Empty where
    no pair is freed."""
    names = component_names(free)
    scales = _scales(design, free)
    have = set(free)
    c0 = np.array([0.0, 0.0, float(geometry.home_height(design))])
    base = np.asarray(geometry.base_points(drawn(design)))
    plat = np.asarray(geometry.platform_points(drawn(design)))
    a = np.asarray(geometry.slider_directions(design))
    phi, tau = np.asarray(design.slider_angles), np.asarray(design.slider_tilts)
    rows = []

    def row(entries):
        v = np.zeros(len(names))
        for name, value in entries:
            v[names.index(name)] += value
        return v / scales

    def points(group, vectors):
        return [(f"{group}[{i}].{_AXES[j]}", vectors[i, j]) for i in range(6) for j in range(3)]

    for j in range(3):
        e = np.eye(3)[j]
        if {"base_point_errors", "metrology_frame"} <= have:
            rows.append(row(points("base_point_errors", np.tile(e, (6, 1)))
                            + [(f"metrology_frame.{FRAME_COMPONENTS[j]}", -1.0)]))
        if {"base_point_errors", "slider_angles", "slider_tilts", "metrology_frame"} <= have:
            turn = np.cross(e, a)                                         # da_i (6, 3)
            d_phi = np.stack([-np.sin(phi) * np.cos(tau), np.cos(phi) * np.cos(tau),
                              np.zeros(6)], -1)
            d_tau = np.stack([-np.cos(phi) * np.sin(tau), -np.sin(phi) * np.sin(tau),
                              np.cos(tau)], -1)
            angles = [np.linalg.lstsq(np.stack([d_phi[i], d_tau[i]], 1), turn[i], rcond=None)[0]
                      for i in range(6)]
            rows.append(row(points("base_point_errors", np.cross(e, base - c0))
                            + [(f"slider_angles[{i}]", angles[i][0]) for i in range(6)]
                            + [(f"slider_tilts[{i}]", angles[i][1]) for i in range(6)]
                            + [(f"metrology_frame.{FRAME_COMPONENTS[3 + j]}", -1.0)]))
        if {"platform_point_errors", "target_frame"} <= have:
            rows.append(row(points("platform_point_errors", np.tile(e, (6, 1)))
                            + [(f"target_frame.{FRAME_COMPONENTS[j]}", 1.0)]))
            rows.append(row(points("platform_point_errors", np.cross(e, plat))
                            + [(f"target_frame.{FRAME_COMPONENTS[3 + j]}", 1.0)]))
    return np.array(rows).reshape(-1, len(names))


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


@functools.partial(batching.jit, static_argnames=("free", "model", "beam_model"))
def _rows(start, free, scales, model, beam_model, data, basis):
    """The scaled Jacobian of each sample's weighted residual (n, 6, m)."""
    m = scales.shape[0] if basis is None else basis.shape[1]
    jac = jax.jacfwd(_residuals)(jnp.zeros(m), (start, free, scales, model, beam_model, data,
                                                basis))
    return jac.reshape(data.inputs.shape[0], 6, -1)


def identification_rows(design: Design, poses, load=None, free=None, model="compliant",
                        position_std=DEFAULT_POSITION_STD,
                        rotation_std=DEFAULT_ROTATION_STD, beam_model: BeamModel = BeamModel(),
                        gauge: bool = True):
    """Each pose's rows of the scaled identification Jacobian (n, 6, m) at `design` (as
    `calibrate` linearises it, the poses' inputs the design's inverse under `load`, or rigid IK
    for the rigid model; m the free parameters less the frames' gauge, `frame_null_space`, or
    every one with `gauge=False`), and those inputs (n, 6) mm."""
    free = tuple(free) if free is not None else (COMPLIANT if model == "compliant"
                                                 else GEOMETRIC)
    poses = np.asarray(poses, np.float64).reshape(-1, 6)
    load = np.zeros(6) if load is None else np.asarray(load, np.float64)
    if model == "rigid":
        inputs = np.asarray(rigid_ik(design, poses)[0])
    else:
        eq = solve_inverse(design, poses, load, model=beam_model)
        if not np.all(np.asarray(eq.converged)):
            raise ValueError(f"the inverse did not converge at candidate poses "
                             f"{np.flatnonzero(~np.asarray(eq.converged)).tolist()[:10]}")
        inputs = np.asarray(eq.inputs)
    start = with_errors(design)
    n = poses.shape[0]
    data = Measurements(jnp.asarray(inputs), jnp.asarray(poses), jnp.asarray(load),
                        jnp.full(n, position_std), jnp.full(n, rotation_std))
    scales = jnp.asarray(_scales(start, free))
    basis = _gauge_basis(start, free)[1] if gauge else None
    return np.asarray(_rows(start, free, scales, model, beam_model, data,
                            None if basis is None else jnp.asarray(basis))), inputs


def calibration_poses(design: Design, n: int, candidates=None, load=None, free=None,
                      model: str = "compliant", seed=0,
                      beam_model: BeamModel = BeamModel()) -> PoseSelection:
    """Picks `n` poses among `candidates` that maximise the D-optimality index, log det J^T J of
    the chosen poses' scaled identification Jacobian (`identification_rows`): greedily, one pose
    at a time, each the one that raises det most (a rank-6 update), from a small ridge
    (1e-9 of the mean information per pose) that keeps unidentifiable directions out of the way.

    Args:
        design: The machine as known (the drawing).
        n: Poses to pick (n >= 1; ten or more for the 55 default parameters: 6 rows each).
        candidates: (m, 6) poses [mm, rad], m >= n; default 20 n random poses within the
            strokes, +-2 mm and +-1 deg about home (`workspace.random_poses`, `seed`). Those
            whose commanded inputs (the inverse under `load`) fall beyond the strokes are left
            out.
        load, free, model, beam_model: As `calibrate` will use them.

    Raises:
        ValueError: n < 1 or more poses asked than candidates.
    """
    from ..analysis.workspace import random_poses

    n = int(n)
    if candidates is None:
        candidates = random_poses(design, 20 * max(n, 1), seed, max_translation=2.0,
                                  max_rotation=1.0 * DEG)
    candidates = np.asarray(candidates, np.float64).reshape(-1, 6)
    if n < 1 or n > candidates.shape[0]:
        raise ValueError(f"n must lie in 1 .. {candidates.shape[0]} (the candidates), got {n}")
    rows, inputs = identification_rows(design, candidates, load, free, model,
                                       beam_model=beam_model)
    usable = np.flatnonzero(np.all(np.asarray(within_stroke(design, inputs)), axis=1))
    if usable.size < n:
        raise ValueError(f"only {usable.size} of {candidates.shape[0]} candidates have their "
                         f"inputs within the strokes; {n} poses asked")
    rows, inputs, candidates = rows[usable], inputs[usable], candidates[usable]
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
    return PoseSelection(candidates[index], inputs[index], usable[index],
                         float(np.linalg.slogdet(total + ridge * np.eye(total.shape[0]))[1]),
                         float(sv[sv > UNIDENTIFIABLE_RTOL * sv[0]].min()))


CANDIDATES = (COMPLIANT, GEOMETRIC + ("hinge_radius",) + FRAMES,
              GEOMETRIC + ("hinge_radii",) + FRAMES, BENCH)
"""`select_model`'s default candidates, nested: the drawing's common hinge radius; with the bench
frames; each hinge's own radius; and each strut's axial stiffness too (`BENCH`)."""


class ModelSelection(NamedTuple):
    """The parameter groups (and element theory) chosen by an information criterion or k-fold
    cross-validation (`select_model`).

    Attributes:
        free: The chosen groups; beam_model: the chosen element theory.
        calibration: The chosen model fitted to every sample (`calibrate`).
        table: One dict per candidate: "free", "beam_model" (its repr), "parameters" (freed,
            less the gauge), "train" (RMS of the weighted residuals of the fit to every sample,
            in noise units: 1 is the noise), "chi2", "bic", and with cross-validation
            "held_out" (the held-out RMS), "held_out_se" (its standard error over the folds),
            "position", "rotation" (held-out RMS per axis over the noise); "chosen", and "note"
            (why a candidate was not fitted).
        folds: k (criterion "cv").
        rule: How the choice was made (stated).
    """

    free: tuple
    beam_model: BeamModel
    calibration: Calibration
    table: tuple
    folds: int
    rule: str

    def summary(self) -> str:
        """The candidates' cross-validated errors, one line each, and the choice."""
        lines = [f"model selection ({self.rule}; residuals in noise units):"]
        for row in self.table:
            mark = "*" if row["chosen"] else " "
            head = f" {mark} {row['parameters']:3d} parameters {row['beam_model']}"
            if row["note"]:
                lines.append(f"{head}: {row['note']}")
                continue
            text = f"{head}: train RMS {row['train']:.3g}, BIC {row['bic']:.6g}"
            if "held_out" in row:
                text += (f", held out {row['held_out']:.3g} +- {row['held_out_se']:.2g} "
                         f"(position {row['position']:.3g}, rotation {row['rotation']:.3g})")
            lines.append(text)
        return "\n".join(lines)


def _weighted_errors(design, data, predicted):
    return np.asarray(_weighted(design, jnp.asarray(data.poses), jnp.asarray(predicted),
                                jnp.asarray(data.position_std), jnp.asarray(data.rotation_std)))


def select_model(design: Design, measurements: Measurements, candidates=CANDIDATES,
                 beam_models=(BeamModel(),), criterion: str = "bic", folds: int = 4, seed=0,
                 model: str = "compliant") -> ModelSelection:
    """Chooses which parameter groups to free (and which element theory to fit), stated by
    `criterion`:

    - "bic", the Bayesian information criterion (Schwarz, "Estimating the dimension of a model",
      Annals of Statistics 6(2), 1978): each candidate fitted to every sample, scored by
      chi^2 + p ln N (chi^2 the sum of the squared weighted residuals, in noise units; p the
      parameters freed less the gauge; N = 6 n the residuals), the least chosen; one fit per
      candidate.
    - "cv", k-fold cross-validation: each candidate fitted `folds` times, each time without one
      fold of the samples, and scored by its prediction of the fold left out (the RMS of the
      weighted residuals: 1 is the noise). The choice is the candidate with the fewest
      parameters whose held-out score is within one standard error of the best (the
      one-standard-error rule: Hastie, Tibshirani and Friedman, "The Elements of Statistical
      Learning", 2nd ed., 2009, sec. 7.10); `folds` + 1 fits per candidate.

    Either way a richer model is taken only where it explains the data by more than its
    parameters buy: a model that fits its own samples better but predicts unseen ones worse
    (overfitting: "train" below "held_out" in the table) is not chosen.

    Args:
        design: The starting machine (the drawing).
        measurements: The samples (all of them; the folds are drawn from them, `seed`).
        candidates: Free sets (tuples of `PARAMETERS` names), default `CANDIDATES`.
        beam_models: Element theories to try with each.
        criterion: "bic" or "cv".
        folds: k >= 2 (criterion "cv").
        model: "compliant" or "rigid" (`calibrate`).

    Returns:
        `ModelSelection`; its `calibration` is the chosen model fitted to every sample.

    Raises:
        ValueError: an unknown criterion, k < 2 or above the samples, or no candidate with
            fewer parameters than (a fold's training) residuals: the message names how many
            samples are needed.
    """
    if criterion not in ("bic", "cv"):
        raise ValueError(f"criterion must be 'bic' or 'cv', got {criterion!r}")
    n = measurements.n_samples
    folds = int(folds)
    if criterion == "cv" and (folds < 2 or folds > n):
        raise ValueError(f"folds must lie in 2 .. {n} (the samples), got {folds}")
    order = np.random.default_rng(seed).permutation(n)
    size = n // folds if criterion == "cv" else 0
    held_sets = [order[k * size:(k + 1) * size] for k in range(folds)]
    rows_available = 6 * (n - size)
    start = with_errors(design)
    table, fitted = [], []
    for free in candidates:
        free = tuple(free)
        p = _scales(start, free).size - frame_null_space(start, free).shape[0]
        for beam_model in (beam_models if model == "compliant" else (BeamModel(),)):
            row = {"free": free, "beam_model": repr(beam_model), "parameters": p,
                   "chosen": False, "note": ""}
            table.append(row)
            if p >= rows_available:
                row["note"] = (f"not fitted: {p} parameters for {rows_available} residuals"
                               + (f" of a fold's training samples ({n - size} of {n})"
                                  if size else f" of {n} samples"))
                continue
            full = calibrate(design, measurements, free, model, beam_model=beam_model)
            weighted = _weighted_errors(full.design, measurements,
                                        _bench_predict(full, measurements, slice(None)))
            chi2 = float(np.sum(weighted ** 2))
            row.update(train=float(np.sqrt(np.mean(weighted ** 2))), chi2=chi2,
                       bic=chi2 + p * np.log(weighted.size))
            if criterion == "cv":
                held = []
                for held_out in held_sets:
                    train = np.setdiff1d(np.arange(n), held_out)
                    fit = calibrate(design, measurements.subset(train), free, model,
                                    beam_model=beam_model)
                    held.append(_weighted_errors(fit.design, measurements.subset(held_out),
                                                 _bench_predict(fit, measurements, held_out)))
                scores = np.array([np.sqrt(np.mean(h ** 2)) for h in held])
                every = np.concatenate(held)
                row.update(held_out=float(np.sqrt(np.mean(every ** 2))),
                           held_out_se=float(scores.std(ddof=1) / np.sqrt(folds)),
                           position=float(np.sqrt(np.mean(every[:, :3] ** 2))),
                           rotation=float(np.sqrt(np.mean(every[:, 3:] ** 2))))
            fitted.append((row, full))
    if not fitted:
        smallest = min(r["parameters"] for r in table)
        need = -(-(smallest + 1) * max(folds if size else 1, 1)
                 // (6 * max(folds - 1 if size else 1, 1)))
        raise ValueError(f"select_model: {n} samples are too few for every candidate (the "
                         f"smallest frees {smallest} parameters); measure at least {need} poses")
    if criterion == "bic":
        row, chosen = min(fitted, key=lambda f: f[0]["bic"])
        rule = "least BIC"
    else:
        best = min(fitted, key=lambda f: f[0]["held_out"])[0]
        within = [f for f in fitted
                  if f[0]["held_out"] <= best["held_out"] + best["held_out_se"]]
        row, chosen = min(within, key=lambda f: (f[0]["parameters"], f[0]["held_out"]))
        rule = f"{folds}-fold cross-validation, one standard error"
    row["chosen"] = True
    return ModelSelection(chosen.free, chosen.beam_model, chosen, tuple(table), folds, rule)


def _bench_predict(fit: Calibration, data: Measurements, index):
    return fit.predict(data.inputs[index], data.load)
