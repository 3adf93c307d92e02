"""Measured poses of a built machine as readable JSON files with units (`save_measurements`,
`load_measurements`); what `calibration.calibrate` fits.

A file holds the platform load during the measurements, the samples' slider inputs (what the
controller commanded or the encoders read) and the measured poses, and optionally each sample's
standard deviations:

    {"hexaflex_measurements": 1,
     "load": {"value": [0, 0, -27, 0, 0, 0], "unit": "N, N*mm"},
     "inputs": {"value": [[q1, ..., q6], ...], "unit": "mm"},
     "poses": {"value": [[x, y, z, rx, ry, rz], ...], "unit": "mm, rad"},
     "position_std": {"value": [2e-5, ...], "unit": "mm"},
     "rotation_std": {"value": [1e-7, ...], "unit": "rad"}}

Poses are relative to the drawing's home (`geometry`), rotations Rz(rz) Ry(ry) Rx(rx); "mm, deg"
is read too. Errors name the field: NaN, mismatched lengths, wrong shapes or units.
"""

import json
import math
import os
import pathlib
from typing import NamedTuple

import numpy as np


VERSION = 1

DEFAULT_POSITION_STD = 2e-5
"""mm: 20 nm, a laser-interferometer or capacitive-gauge bench's noise."""
DEFAULT_ROTATION_STD = 1e-7
"""rad: 0.1 urad, an autocollimator's noise."""


class Measurements(NamedTuple):
    """Measured samples of a machine (n samples).

    Attributes:
        inputs: (n, 6) slider inputs, mm.
        poses: (n, 6) measured poses [x, y, z mm from the drawing's home, rx, ry, rz rad].
        load: (6,) the platform wrench while measuring [N, N*mm].
        position_std: (n,) each sample's position noise (standard deviation per axis), mm.
        rotation_std: (n,) each sample's rotation noise, rad.
    """

    inputs: np.ndarray
    poses: np.ndarray
    load: np.ndarray
    position_std: np.ndarray
    rotation_std: np.ndarray

    @property
    def n_samples(self) -> int:
        """The number of samples n."""
        return self.inputs.shape[0]

    def subset(self, index) -> "Measurements":
        """The samples at `index` (an index array or slice), the same load."""
        return Measurements(self.inputs[index], self.poses[index], self.load,
                            self.position_std[index], self.rotation_std[index])


def measurements(inputs, poses, load=None, position_std=None, rotation_std=None) -> Measurements:
    """Checked `Measurements` (ValueError naming the field): inputs and poses (n, 6), finite and of
    the same length n >= 1; a finite load (6,) (zero by default); standard deviations (n,) or
    scalars, positive and finite (default `DEFAULT_POSITION_STD`, `DEFAULT_ROTATION_STD`)."""
    inputs = _array("inputs", inputs, 2)
    poses = _array("poses", poses, 2)
    for name, value in (("inputs", inputs), ("poses", poses)):
        if value.shape[1:] != (6,) or value.shape[0] < 1:
            raise ValueError(f"measurements: {name} must have shape (n, 6) with n >= 1, got "
                             f"{value.shape}")
    if inputs.shape[0] != poses.shape[0]:
        raise ValueError(f"measurements: inputs has {inputs.shape[0]} samples but poses has "
                         f"{poses.shape[0]}")
    n = inputs.shape[0]
    load = np.zeros(6) if load is None else _array("load", load, 1)
    if load.shape != (6,):
        raise ValueError(f"measurements: load must be a wrench (6,) [N, N*mm], got {load.shape}")
    stds = []
    for name, value, default in (("position_std", position_std, DEFAULT_POSITION_STD),
                                 ("rotation_std", rotation_std, DEFAULT_ROTATION_STD)):
        value = np.full(n, default) if value is None else _array(name, value, None)
        value = np.broadcast_to(value, (n,)).copy() if value.ndim == 0 else value
        if value.shape != (n,) or not np.all(value > 0):
            raise ValueError(f"measurements: {name} must be positive, a scalar or ({n},), got "
                             f"{value}")
        stds.append(value)
    return Measurements(inputs, poses, load, *stds)


def _array(name, value, ndim):
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"measurements: {name} must be numbers, got {value!r}") from None
    if ndim is not None and array.ndim != ndim:
        raise ValueError(f"measurements: {name} must have {ndim} dimension(s), got shape "
                         f"{array.shape}")
    bad = ~np.isfinite(array)
    if np.any(bad):
        where = np.argwhere(bad)[:5].tolist()
        raise ValueError(f"measurements: {name} holds non-finite numbers (NaN or inf) at "
                         f"{where}")
    return array


_UNITS = {"load": ("N, N*mm",), "inputs": ("mm",), "poses": ("mm, rad", "mm, deg"),
          "position_std": ("mm",), "rotation_std": ("rad", "deg")}


def save_measurements(data: Measurements, path) -> pathlib.Path:
    """Writes `data` to `path` as JSON (see the module docstring); returns the path."""
    data = measurements(*data)
    out = {"hexaflex_measurements": VERSION}
    for name, unit in (("load", "N, N*mm"), ("inputs", "mm"), ("poses", "mm, rad"),
                       ("position_std", "mm"), ("rotation_std", "rad")):
        out[name] = {"value": np.asarray(getattr(data, name)).tolist(), "unit": unit}
    path = pathlib.Path(path)
    part = path.with_name(f".{path.name}.{os.getpid()}.part")
    part.write_text("{\n" + ",\n".join(f" {json.dumps(k)}: {json.dumps(v)}"
                                        for k, v in out.items()) + "\n}\n")
    os.replace(part, path)
    return path


def load_measurements(path) -> Measurements:
    """The `Measurements` in a JSON file (see the module docstring).

    Raises:
        ValueError: not JSON, another format version, unknown or missing fields, a unit other
            than the field's, NaN or infinite numbers, wrong shapes or mismatched lengths; the
            message names the file and the field.
    """
    text = pathlib.Path(path).read_text()
    try:
        raw = json.loads(text, parse_constant=float)
    except json.JSONDecodeError as error:
        raise ValueError(f"{path}: not JSON ({error})") from None
    if not isinstance(raw, dict):
        raise ValueError(f"{path}: a measurements file holds a JSON object")
    version = raw.get("hexaflex_measurements")
    if version != VERSION or isinstance(version, bool):
        raise ValueError(f"{path}: format version {version!r} (hexaflex_measurements), expected "
                         f"{VERSION}")
    required, optional = {"load", "inputs", "poses"}, {"position_std", "rotation_std"}
    keys = set(raw) - {"hexaflex_measurements"}
    unknown, missing = sorted(keys - required - optional), sorted(required - keys)
    if unknown or missing:
        raise ValueError(f"{path}: unknown fields {unknown}, missing fields {missing}")
    values = {}
    for name in keys:
        entry = raw[name]
        if not (isinstance(entry, dict) and set(entry) == {"value", "unit"}):
            raise ValueError(f"{path}: {name} must be {{\"value\": ..., \"unit\": "
                             f"\"{_UNITS[name][0]}\"}}, got {entry!r}")
        if entry["unit"] not in _UNITS[name]:
            raise ValueError(f"{path}: {name} is in {' or '.join(map(repr, _UNITS[name]))}, got "
                             f"unit {entry['unit']!r}")
        try:
            value = _array(name, entry["value"], None)
        except ValueError as error:
            raise ValueError(f"{path}: {error}") from None
        if entry["unit"] == "mm, deg":
            value = value.copy()
            value[..., 3:] *= math.pi / 180.0
        elif entry["unit"] == "deg":
            value = value * (math.pi / 180.0)
        values[name] = value
    try:
        return measurements(values["inputs"], values["poses"], values["load"],
                            values.get("position_std"), values.get("rotation_std"))
    except ValueError as error:
        raise ValueError(f"{path}: {error}") from None


def random_frames(rng, position: float = 0.05, rotation: float = 5e-4) -> list:
    """The two bench frames (metrology, target) of `simulate` drawn uniformly: each (6,)
    [offset within +-`position` mm (3), rotation vector within +-`rotation` rad (3)]; `rng` a
    numpy Generator."""
    return [np.r_[rng.uniform(-position, position, 3), rng.uniform(-rotation, rotation, 3)]
            for _ in range(2)]


def noise_ratios(errors, position_std=DEFAULT_POSITION_STD,
                 rotation_std=DEFAULT_ROTATION_STD) -> tuple:
    """How far errors (n, 6) [mm, rad] (prediction minus reading: `tolerance.pose_errors`) are
    from the bench's noise: the RMS of each axis over its standard deviation (mm, rad), and of
    the position and the rotation axes together. Returns (position, rotation, axes (6,) list):
    1 is an error at the noise, a perfect model's prediction."""
    e = np.asarray(errors, np.float64).reshape(-1, 6)
    noise = np.r_[np.full(3, position_std), np.full(3, rotation_std)]
    axes = np.sqrt(np.mean(e ** 2, axis=0)) / noise
    return (float(np.sqrt(np.mean(axes[:3] ** 2))), float(np.sqrt(np.mean(axes[3:] ** 2))),
            axes.tolist())


def simulate(machine, inputs, load=None, rng=None, bench: str = "model", metrology=None,
             target=None, position_std=DEFAULT_POSITION_STD,
             rotation_std=DEFAULT_ROTATION_STD, model=None) -> Measurements:
    """A simulated bench: `machine`'s (a `Design`, as built) poses at slider inputs (n, 6) mm
    under `load` [N, N*mm] (default zero), seen through the bench frames (`metrology`, `target`:
    (6,) [mm, rad] each, `calibration.measured_poses`; default none), plus normal noise of
    `position_std` mm and `rotation_std` rad per axis (`rng`: a numpy Generator or seed; None:
    no noise).

    bench: "model", the toolkit's forward solve at the machine's mesh and element theory `model`
    (`BeamModel`, default Timoshenko); "opensees", OpenSees' (`fe.opensees_forward`: Euler-
    Bernoulli corotational beams at the machine's mesh, the as-built geometry drawn there; needs
    openseespy), one pose at a time.

    Raises:
        ValueError: an unknown bench; RuntimeError where a pose's solve does not converge (named).
    """
    import jax.numpy as jnp

    from ..beams.beam import BeamModel
    from ..compliant.equilibrium import solve_forward
    from ..core.newton import SolverConfig
    from .calibration import measured_poses

    inputs = _array("inputs", inputs, 2)
    load = np.zeros(6) if load is None else _array("load", load, 1)
    if bench == "model":
        # 1e-7 N: a fine Euler-Bernoulli mesh's round-off floor lies near the calibration's
        # 3e-8 N (measured: 5.9e-8 N at 1 of 40 poses, 8 elements per hinge); 1e-7 N moves the
        # platform some 1e-10 mm, far below a bench's noise
        eq = solve_forward(machine, inputs, load, config=SolverConfig(tol=1e-7, refresh="always"),
                           model=BeamModel() if model is None else model)
        pose, ok = np.asarray(eq.pose), np.asarray(eq.converged)
    elif bench == "opensees":
        from ..verify import fe
        solved = fe.opensees_forward_many(machine, inputs, load)
        pose = np.array([s.pose for s in solved])
        ok = np.array([s.converged for s in solved])
    else:
        raise ValueError(f"bench must be 'model' or 'opensees', got {bench!r}")
    if not np.all(ok):
        raise RuntimeError(f"the {bench} bench did not converge at samples "
                           f"{np.flatnonzero(~ok).tolist()[:10]}")
    frames = [None if f is None else jnp.asarray(f, jnp.float64) for f in (metrology, target)]
    pose = np.asarray(measured_poses(jnp.asarray(pose), *frames))
    if rng is not None:
        rng = np.random.default_rng(rng)
        pose = pose + np.concatenate([rng.normal(0.0, position_std, (len(pose), 3)),
                                      rng.normal(0.0, rotation_std, (len(pose), 3))], axis=1)
    return measurements(inputs, pose, load, position_std, rotation_std)
