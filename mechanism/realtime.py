"""Corrected inverse kinematics for controllers: pose -> compliant slider inputs in plain numpy
and in generated C, fitted once to `equilibrium.solve_inverse` over a region of the workspace.

The evaluator is closed-form rigid IK plus a fitted correction. The correction is stored as an
effective change dL_i of each limb's length (the rigid limb length that gives the compliant
input, mm), and dL itself through the wrench-like vector W = G^T dL, G's rows the limbs' unit
lines [u_i, (P_i - c) x u_i / r] (u_i the rigid limb direction, r the platform radius). W is a
Chebyshev polynomial in the scaled pose, fitted by least squares. Measured on the paper's
structure (a) at degree 6: 15 nm max error this way against 49 nm fitting the input
corrections directly; the 6x6 solve dL = G^-T W takes the inverse of the limbs' geometry out of
the fit (the axial forces balance the load through G^T).

Outside its region an evaluator never extrapolates: `CorrectedIK.__call__` raises ValueError
naming why, `CorrectedIK.evaluate` and the C function return a nonzero status (`STATUS`) and
NaN inputs. Lengths in mm, angles in rad (pose [x, y, z from home, rx, ry, rz], rotation
Rz(rz) Ry(ry) Rx(rx), as in `kinematics`).
"""

import dataclasses
import inspect
import itertools
import json
import math
import pathlib
import time

import numpy as np

from . import equilibrium, geometry, reference
from .beam import BeamModel
from .design import Design
from .newton import SolverConfig
from .solution import Result, describe


FORMAT = "hexaflex.realtime.corrected_ik/1"

STATUS = {0: "ok", 1: "non-finite pose", 2: "orientation beyond the region's max_rotation",
          3: "translation beyond the fitted box", 4: "rigid IK has no real solution",
          5: "a rigid slider input beyond the region's strokes"}
"""Status codes of `CorrectedIK.evaluate` and the generated C function (0: inside the region)."""

_NAMES = ("x", "y", "z", "rx", "ry", "rz")


@dataclasses.dataclass(frozen=True)
class Region:
    """Where a fit holds: every rigid-IK input within [stroke_min, stroke_max] (mm; None: the
    design's), |rx|, |ry|, |rz| <= max_rotation (rad, scalar or (3,)) and, where given,
    |x|, |y|, |z| <= max_translation (mm, scalar or (3,))."""

    max_rotation: object = float(np.radians(1.0))
    max_translation: object = None
    stroke_min: float | None = None
    stroke_max: float | None = None


def _rigid_geometry(design: Design) -> dict:
    """The rigid geometry the evaluator needs, numpy float64: base points B_i (6, 3) mm (slider
    ends at zero input), slider directions a_i (6, 3), platform points M_i (6, 3) mm, home
    height z0 mm, the six limb lengths (6,) mm (per limb, as built, where `geometry` has
    `limb_lengths`; else the design's one `limb_length`)."""
    lengths = getattr(geometry, "limb_lengths", None)
    return {"base": np.asarray(geometry.base_points(design), np.float64),
            "directions": np.asarray(geometry.slider_directions(design), np.float64),
            "platform": np.asarray(geometry.platform_points(design), np.float64),
            "home_height": float(geometry.home_height(design)),
            "lengths": np.array(np.broadcast_to(np.asarray(lengths(design) if lengths else
                                                           design.limb_length, np.float64), (6,)))}


# ---- the evaluator: numpy only (its source is also written out by `evaluator_source`) --------

def _rotation(angles):
    """Rz(rz) Ry(ry) Rx(rx) for angles (n, 3) rad, shape (n, 3, 3)."""
    cx, cy, cz = np.cos(angles).T
    sx, sy, sz = np.sin(angles).T
    return np.stack([np.stack([cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx], -1),
                     np.stack([sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx], -1),
                     np.stack([-sy, cy * sx, cy * cx], -1)], -2)


def _root(b, c):
    """The root of s^2 + 2 b s + c = 0 that `kinematics.ik_one` takes, real where b^2 >= c."""
    disc = b * b - c
    real = disc >= 0
    root = np.sqrt(np.where(real, disc, 0.0))
    large = b + np.where(b >= 0, 1.0, -1.0) * root
    small = np.where(large == 0, 0.0, -c / np.where(large == 0, 1.0, large))
    return np.where(real, small, -b), real


def _rigid(arrays, poses):
    """Rigid IK of poses (n, 6): inputs (n, 6) mm, real flags (n, 6), and the platform points
    (n, 6, 3), centres (n, 3) and w = B - P (n, 6, 3), b = a . w (n, 6) reused by the correction."""
    centre = poses[:, :3] + np.array([0.0, 0.0, arrays["home_height"]])
    points = centre[:, None, :] + arrays["platform"] @ np.swapaxes(_rotation(poses[:, 3:]), 1, 2)
    w = arrays["base"] - points
    b = np.sum(arrays["directions"] * w, axis=-1)
    ww = np.sum(w * w, axis=-1)
    inputs, real = _root(b, ww - arrays["lengths"] ** 2)
    return inputs, real, points, centre, w, b, ww


def _status(arrays, poses, inputs, real):
    """Status codes (n,) of poses (n, 6) and their rigid inputs (`STATUS`; the first that fails)."""
    finite = np.all(np.isfinite(poses), axis=1)
    safe = np.where(finite[:, None], poses, 0.0)
    checks = [finite,
              np.all(np.abs(safe[:, 3:]) <= arrays["max_rotation"], axis=1),
              np.all((safe[:, :3] >= arrays["lower"][:3]) & (safe[:, :3] <= arrays["upper"][:3]),
                     axis=1),
              np.all(real, axis=1),
              np.all((inputs >= arrays["stroke_min"]) & (inputs <= arrays["stroke_max"]), axis=1)]
    status = np.zeros(len(poses), np.int64)
    for code in range(len(checks), 0, -1):
        status = np.where(checks[code - 1], status, code)
    return status


def _lines(arrays, inputs, points, centre):
    """Rows [u_i, (P_i - c) x u_i / r] (n, 6, 6) of the rigid limbs' unit lines."""
    ends = arrays["base"] + inputs[..., None] * arrays["directions"]
    u = points - ends
    u = u / np.sqrt(np.sum(u * u, axis=-1))[..., None]
    return np.concatenate([u, np.cross(points - centre[:, None, :], u) / arrays["moment_scale"]],
                          axis=-1)


def _basis(arrays, poses):
    """Chebyshev product basis (n, terms) at poses (n, 6) scaled onto the fitted box."""
    lower, upper, exponents = arrays["lower"], arrays["upper"], arrays["exponents"]
    x = (2.0 * poses - (lower + upper)) / (upper - lower)
    degree = int(exponents.max()) if exponents.size else 0
    table = [np.ones_like(x), x]
    for _ in range(2, degree + 1):
        table.append(2.0 * x * table[-1] - table[-2])
    table = np.stack(table[:degree + 1], axis=-1)          # (n, 6, degree + 1)
    out = table[:, 0, exponents[:, 0]]
    for j in range(1, 6):
        out = out * table[:, j, exponents[:, j]]
    return out


def _inputs_at(arrays, poses, targets):
    """Slider inputs (n, 6) mm from fitted targets W (n, 6) mm: dL = G^-T W, then the rigid root
    with limb lengths L + dL. Also returns the rigid inputs and real flags."""
    rigid, real, points, centre, w, b, ww = _rigid(arrays, poses)
    lines = _lines(arrays, rigid, points, centre)
    change = np.linalg.solve(np.swapaxes(lines, 1, 2), targets[..., None])[..., 0]
    inputs, _ = _root(b, ww - (arrays["lengths"] + change) ** 2)
    return inputs, rigid, real


def _evaluate(arrays, poses):
    """Corrected inputs (n, 6) mm, NaN outside the region, and status codes (n,), poses (n, 6)."""
    poses = np.asarray(poses, np.float64)
    safe = np.where(np.isfinite(poses), poses, 0.0)
    rigid, real = _rigid(arrays, safe)[:2]
    status = _status(arrays, poses, rigid, real)
    inside = status == 0
    inputs = np.full(poses.shape, np.nan)
    if np.any(inside):
        at = safe[inside]
        inputs[inside] = _inputs_at(arrays, at, _basis(arrays, at) @ arrays["coefficients"])[0]
    return inputs, status


def _scalars(arrays):
    """Plain-Python copies of the arrays `_evaluate_one` reads (cached in `arrays`)."""
    cached = arrays.get("_scalars")
    if cached is None:
        lower, upper = arrays["lower"].tolist(), arrays["upper"].tolist()
        cached = {"base": arrays["base"].tolist(), "directions": arrays["directions"].tolist(),
                  "platform": arrays["platform"].tolist(), "lengths": arrays["lengths"].tolist(),
                  "rotation": arrays["max_rotation"].tolist(), "lower": lower, "upper": upper,
                  "mid": [lower[j] + upper[j] for j in range(6)],
                  "span": [upper[j] - lower[j] for j in range(6)],
                  **_split_basis(arrays["exponents"]), "degree": int(arrays["exponents"].max())}
        arrays["_scalars"] = cached
    return cached


def _rigid_one(arrays, pose):
    """Status code of one pose (a sequence of 6 floats [mm, rad]) and, inside the region, what
    the correction reuses: (b_i, |w_i|^2, unit-line rows) of the rigid limbs, Python floats."""
    k = _scalars(arrays)
    x, y, z, rx, ry, rz = (float(v) for v in pose)
    if not all(v - v == 0 for v in (x, y, z, rx, ry, rz)):
        return 1, None
    if abs(rx) > k["rotation"][0] or abs(ry) > k["rotation"][1] or abs(rz) > k["rotation"][2]:
        return 2, None
    lo, hi = k["lower"], k["upper"]
    if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2]):
        return 3, None
    cx, cy, cz, sx, sy, sz = (math.cos(rx), math.cos(ry), math.cos(rz), math.sin(rx),
                              math.sin(ry), math.sin(rz))
    r = ((cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx),
         (sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx), (-sy, cy * sx, cy * cx))
    c = (x, y, z + arrays["home_height"])
    smin, smax, scale = arrays["stroke_min"], arrays["stroke_max"], arrays["moment_scale"]
    bs, wws, lines, real, inside = [], [], [], True, True
    for i in range(6):
        m, base, a, length = k["platform"][i], k["base"][i], k["directions"][i], k["lengths"][i]
        p = [c[j] + r[j][0] * m[0] + r[j][1] * m[1] + r[j][2] * m[2] for j in range(3)]
        w = [base[j] - p[j] for j in range(3)]
        b = a[0] * w[0] + a[1] * w[1] + a[2] * w[2]
        ww = w[0] * w[0] + w[1] * w[1] + w[2] * w[2]
        disc = b * b - (ww - length * length)
        if not disc >= 0:
            real = False
            continue
        large = b + math.copysign(math.sqrt(disc), 1.0 if b >= 0 else -1.0)
        s = 0.0 if large == 0 else -(ww - length * length) / large
        inside = inside and smin <= s <= smax
        u = [p[j] - base[j] - s * a[j] for j in range(3)]
        n = math.sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2])
        u = [u[j] / n for j in range(3)]
        arm = [p[j] - c[j] for j in range(3)]
        lines.append((u[0], u[1], u[2], (arm[1] * u[2] - arm[2] * u[1]) / scale,
                      (arm[2] * u[0] - arm[0] * u[2]) / scale,
                      (arm[0] * u[1] - arm[1] * u[0]) / scale))
        bs.append(b)
        wws.append(ww)
    if not real:
        return 4, None
    if not inside:
        return 5, None
    return 0, (bs, wws, lines)


def _split_basis(exponents):
    """Index tables of `_evaluate_one`'s basis: each term the product of a translation part and
    a rotation part, each part a product of three Chebyshev values (flat indices into the
    (6, degree + 1) table), so that only 2 x (distinct parts) triple products are formed."""
    degree = int(exponents.max()) if exponents.size else 0
    parts = sorted({tuple(e[:3]) for e in exponents.tolist()} | {tuple(e[3:]) for e in
                                                                    exponents.tolist()})
    where = {q: n for n, q in enumerate(parts)}
    flat = np.array([[[j * (degree + 1) + q[j] for q in parts] for j in range(3)],
                     [[(j + 3) * (degree + 1) + q[j] for q in parts] for j in range(3)]])
    return {"halves": flat,
            "left": np.array([where[tuple(e[:3])] for e in exponents.tolist()]),
            "right": np.array([where[tuple(e[3:])] for e in exponents.tolist()])}


def _evaluate_one(arrays, pose):
    """Corrected inputs (list of 6, mm; None outside the region) and the status code of one pose
    (a sequence of 6 floats [mm, rad]): the arithmetic of `_evaluate`, in Python floats where
    numpy's call overhead on (6,) arrays would dominate."""
    status, rigid = _rigid_one(arrays, pose)
    if status:
        return None, status
    bs, wws, lines = rigid
    k = _scalars(arrays)
    x, y, z, rx, ry, rz = (float(v) for v in pose)
    table = []
    for j, v in enumerate((x, y, z, rx, ry, rz)):
        t = (2.0 * v - k["mid"][j]) / k["span"][j]
        row = [1.0, t]
        for _ in range(2, k["degree"] + 1):
            row.append(2.0 * t * row[-1] - row[-2])
        table.append(row[:k["degree"] + 1])
    table = np.array(table).ravel()
    half = np.take(table, k["halves"])                   # (2, 3, halves): xyz and rotations
    half = half[:, 0] * half[:, 1] * half[:, 2]
    basis = np.take(half[0], k["left"]) * np.take(half[1], k["right"])
    change = np.linalg.solve(np.array(lines).T, basis @ arrays["coefficients"]).tolist()
    out = []
    for i in range(6):
        length = k["lengths"][i] + change[i]
        b, cc = bs[i], wws[i] - length * length
        large = b + math.copysign(math.sqrt(b * b - cc), 1.0 if b >= 0 else -1.0)
        out.append(0.0 if large == 0 else -cc / large)
    return out, 0


_ARRAY_FIELDS = ("base", "directions", "platform", "lengths", "max_rotation", "lower", "upper",
                 "exponents", "coefficients")


def _arrays_from_json(data):
    """The evaluator's arrays from a saved file's dict (`CorrectedIK.save`)."""
    if data.get("format") != "hexaflex.realtime.corrected_ik/1":
        raise ValueError(f"not a corrected-IK file: format {data.get('format')!r}")
    scalars = ("home_height", "moment_scale", "stroke_min", "stroke_max")
    arrays = {k: float(data[k]) for k in scalars}
    for k in _ARRAY_FIELDS:
        arrays[k] = np.asarray(data[k]["value"], np.int64 if k == "exponents" else np.float64)
    return arrays


_EVALUATOR = (_rotation, _root, _rigid, _status, _lines, _basis, _inputs_at, _evaluate,
              _scalars, _rigid_one, _split_basis, _evaluate_one, _arrays_from_json)


def evaluator_source() -> str:
    """A stand-alone Python module (numpy and json only, no `mechanism`) that evaluates a saved
    file: `evaluate(arrays, poses) -> (inputs mm, status)`, `load(path) -> arrays`."""
    head = ('"""Corrected inverse kinematics from a hexaflex JSON file (generated by\n'
            'mechanism.realtime; numpy only). evaluate(load(path), poses (n, 6) [mm, rad]) ->\n'
            '(inputs (n, 6) mm, NaN outside the region; status (n,), 0 inside)."""\n\n'
            "import json\nimport math\n\nimport numpy as np\n\n\n"
            f"STATUS = {STATUS!r}\n_ARRAY_FIELDS = {_ARRAY_FIELDS!r}\n\n\n")
    body = "\n\n".join(inspect.getsource(f) for f in _EVALUATOR)
    tail = ("\n\ndef evaluate(arrays, poses):\n"
            '    """Inputs (n, 6) mm (NaN outside) and status codes (n,) for poses (n, 6)."""\n'
            "    return _evaluate(arrays, np.atleast_2d(poses))\n\n\n"
            "def evaluate_one(arrays, pose):\n"
            '    """Inputs (list of 6, mm; None outside) and the status code of one pose."""\n'
            "    return _evaluate_one(arrays, pose)\n\n\n"
            "def load(path):\n"
            '    """The evaluator arrays of a saved corrected-IK JSON file."""\n'
            "    with open(path) as f:\n"
            "        return _arrays_from_json(json.load(f))\n")
    return head + body + tail


# ---- the fitted object ------------------------------------------------------------------------

def _as_pose(pose):
    pose = np.asarray(pose, dtype=np.float64)
    if pose.shape != (6,):
        raise ValueError(f"pose must have shape (6,) [x, y, z mm, rx, ry, rz rad], got shape "
                         f"{pose.shape}")
    return pose


def _why(arrays, pose, code) -> str:
    """The sentence for a pose outside the region, naming the field."""
    if code == 1:
        bad = [_NAMES[k] for k in range(6) if not np.isfinite(pose[k])]
        return f"pose {', '.join(bad)} not finite"
    if code == 2:
        k = int(np.argmax(np.abs(pose[3:]) - arrays["max_rotation"]))
        return (f"pose {_NAMES[3 + k]} = {pose[3 + k]:.6g} rad beyond the region's "
                f"+-{arrays['max_rotation'][k]:.6g} rad")
    if code == 3:
        k = int(np.argmax(np.maximum(arrays["lower"][:3] - pose[:3], pose[:3]
                                     - arrays["upper"][:3])))
        return (f"pose {_NAMES[k]} = {pose[k]:.6g} mm outside the fitted box "
                f"[{arrays['lower'][k]:.6g}, {arrays['upper'][k]:.6g}] mm")
    rigid, real = _rigid(arrays, pose[None])[:2]
    if code == 4:
        return f"rigid IK of limb(s) {list(np.flatnonzero(~real[0]))} has no real solution"
    over = [f"{k}: {rigid[0, k]:.6g} mm" for k in range(6)
            if not arrays["stroke_min"] <= rigid[0, k] <= arrays["stroke_max"]]
    return (f"rigid slider input(s) {', '.join(over)} beyond the strokes "
            f"[{arrays['stroke_min']}, {arrays['stroke_max']}] mm")


@dataclasses.dataclass(frozen=True, eq=False)
class CorrectedIK:
    """A fitted corrected inverse: pose -> compliant slider inputs (mm), plain numpy.

    Attributes:
        arrays: The evaluator's data (rigid geometry mm, region, box, exponents, coefficients).
        info: What the fit was: design, load (N, N*mm), degree, samples, errors, times.
    """

    arrays: dict
    info: dict

    def __call__(self, pose) -> np.ndarray:
        """Slider inputs (6,) mm of one pose [x, y, z mm, rx, ry, rz rad], (6,).

        Raises:
            ValueError: for a pose of the wrong shape, a non-finite one, or one outside the
                region (never extrapolates; the message names the field).
        """
        pose = _as_pose(pose)
        inputs, status = _evaluate_one(self.arrays, pose)
        if status:
            raise ValueError(f"pose outside the corrected-IK region: "
                             f"{_why(self.arrays, pose, status)}")
        return np.array(inputs)

    def evaluate(self, poses):
        """Inputs (n, 6) mm, NaN outside the region, and status codes (n,) (`STATUS`) of poses
        (n, 6) or (6,) [mm, rad]: the flag form, no exception outside."""
        poses = np.asarray(poses, np.float64)
        if poses.ndim not in (1, 2) or poses.shape[-1] != 6:
            raise ValueError(f"poses must have shape (6,) or (n, 6), got {poses.shape}")
        return _evaluate(self.arrays, np.atleast_2d(poses))

    def in_region(self, pose) -> bool:
        """Whether one pose (6,) [mm, rad] lies in the fitted region (False for non-finite)."""
        return _rigid_one(self.arrays, _as_pose(pose))[0] == 0

    def evaluate_one(self, pose):
        """The flag form for one pose (6,): (inputs (6,) mm or None outside, status code)."""
        inputs, status = _evaluate_one(self.arrays, pose)
        return (None if inputs is None else np.array(inputs)), status

    def rigid(self, poses):
        """Rigid IK of poses (n, 6) from the stored geometry: inputs (n, 6) mm, real flags."""
        return _rigid(self.arrays, np.atleast_2d(np.asarray(poses, np.float64)))[:2]

    def to_json(self) -> dict:
        """The file's contents: arrays with units, the fit's info."""
        a = self.arrays
        units = {"base": "mm", "directions": "1", "platform": "mm", "lengths": "mm",
                 "max_rotation": "rad", "lower": "mm, mm, mm, rad, rad, rad",
                 "upper": "mm, mm, mm, rad, rad, rad", "exponents": "1",
                 "coefficients": "mm (W = G^T dL, rows terms, columns W_0..W_5)"}
        data = {"format": FORMAT,
                "description": "pose [x, y, z mm from home, rx, ry, rz rad] -> slider inputs mm: "
                               "rigid IK with limb lengths L + dL, dL = G^-T W, W a Chebyshev "
                               "polynomial of the pose scaled onto [lower, upper]",
                "home_height": a["home_height"], "home_height_unit": "mm",
                "moment_scale": a["moment_scale"], "moment_scale_unit": "mm",
                "stroke_min": a["stroke_min"], "stroke_max": a["stroke_max"],
                "stroke_unit": "mm", "info": self.info}
        for k in _ARRAY_FIELDS:
            data[k] = {"unit": units[k], "value": a[k].tolist()}
        return data

    def save(self, path):
        """Writes the JSON file (`load` reads it back: bit-identical outputs)."""
        pathlib.Path(path).write_text(json.dumps(self.to_json()))

    def write_evaluator(self, path):
        """Writes the stand-alone numpy evaluator module (`evaluator_source`)."""
        pathlib.Path(path).write_text(evaluator_source())

    def c_source(self) -> str:
        """C99 source (libm only) of `int hexaflex_cik(const double pose[6], double inputs[6])`:
        0 inside the region, else the `STATUS` code (inputs then NaN)."""
        return _c_source(self.arrays)

    def write_c(self, path):
        """Writes `c_source()` to a file."""
        pathlib.Path(path).write_text(self.c_source())


def load(path) -> CorrectedIK:
    """A `CorrectedIK` from a file written by `CorrectedIK.save`."""
    data = json.loads(pathlib.Path(path).read_text())
    return CorrectedIK(_arrays_from_json(data), data.get("info", {}))


# ---- the fit ----------------------------------------------------------------------------------

def _exponents(degree: int) -> np.ndarray:
    """Multi-indices of total degree <= degree in 6 variables, by degree then lexicographic,
    (terms, 6): every term's parent (its last nonzero power set to 0) comes before it."""
    terms = [k for k in itertools.product(range(degree + 1), repeat=6) if sum(k) <= degree]
    return np.array(sorted(terms, key=lambda k: (sum(k), k)), np.int64).reshape(-1, 6)


def _region_arrays(design: Design, region: Region) -> dict:
    rot = np.broadcast_to(np.asarray(region.max_rotation, np.float64), (3,)).copy()
    smin = float(design.stroke_min if region.stroke_min is None else region.stroke_min)
    smax = float(design.stroke_max if region.stroke_max is None else region.stroke_max)
    if not (np.all(rot >= 0) and np.all(np.isfinite(rot))):
        raise ValueError(f"region.max_rotation must be finite and >= 0 rad, got {rot}")
    if not smin < smax:
        raise ValueError(f"region strokes: stroke_min ({smin} mm) must be below stroke_max "
                         f"({smax} mm)")
    arrays = dict(_rigid_geometry(design), max_rotation=rot, stroke_min=smin, stroke_max=smax,
                  moment_scale=float(design.platform_radius))
    return arrays


def _draw(arrays, rng, n, half):
    """n candidate poses uniform in the box +-half (3,) mm, +-max_rotation."""
    return np.concatenate([rng.uniform(-half, half, (n, 3)),
                           rng.uniform(-arrays["max_rotation"], arrays["max_rotation"], (n, 3))],
                          axis=1)


def _inside_strokes(arrays, poses):
    rigid, real = _rigid(arrays, poses)[:2]
    return np.all(real & (rigid >= arrays["stroke_min"]) & (rigid <= arrays["stroke_max"]),
                  axis=1)


def _fitted_box(arrays, region, rng, candidates=200_000):
    """The box (lower, upper (6,)) around the region's translations, from rigid IK on random
    candidates in a box grown until the region lies well inside it, padded by 1 % of its span."""
    limit = None if region.max_translation is None else \
        np.broadcast_to(np.asarray(region.max_translation, np.float64), (3,))
    half = np.full(3, 2.0 * (arrays["stroke_max"] - arrays["stroke_min"]))
    if limit is not None:
        half = np.minimum(half, limit)
    for _ in range(6):
        poses = _draw(arrays, rng, candidates, half)
        inside = poses[_inside_strokes(arrays, poses)]
        if len(inside) < 100:
            raise ValueError(f"the region is empty or nearly so: {len(inside)} of {candidates} "
                             f"candidate poses within +-{half} mm have every rigid input within "
                             f"[{arrays['stroke_min']}, {arrays['stroke_max']}] mm")
        extent = np.max(np.abs(inside[:, :3]), axis=0)
        grow = extent > 0.9 * half
        if limit is not None:
            grow &= half < limit
        if not np.any(grow):
            break
        half = np.where(grow, 2.0 * half, half) if limit is None else \
            np.where(grow, np.minimum(2.0 * half, limit), half)
    lo, hi = inside[:, :3].min(axis=0), inside[:, :3].max(axis=0)
    pad = 0.01 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    if limit is not None:
        lo, hi = np.maximum(lo, -limit), np.minimum(hi, limit)
    lower = np.concatenate([lo, -arrays["max_rotation"]])
    upper = np.concatenate([hi, arrays["max_rotation"]])
    if np.any(upper <= lower):
        flat = [_NAMES[k] for k in np.flatnonzero(upper <= lower)]
        raise ValueError(f"the region has no extent in {flat}")
    return lower, upper


def sample_region(cik_or_arrays, n: int, rng) -> np.ndarray:
    """n poses (n, 6) [mm, rad] uniform in a fit's region (rejection from its box)."""
    arrays = cik_or_arrays.arrays if isinstance(cik_or_arrays, CorrectedIK) else cik_or_arrays
    rng = np.random.default_rng(rng)
    found, count = [], 0
    for _ in range(10_000):
        poses = rng.uniform(arrays["lower"], arrays["upper"], (max(4 * n, 1000), 6))
        rigid, real = _rigid(arrays, poses)[:2]
        poses = poses[_status(arrays, poses, rigid, real) == 0]
        found.append(poses)
        count += len(poses)
        if count >= n:
            return np.concatenate(found)[:n]
    raise ValueError(f"only {count} poses found in the region")


def _targets(arrays, poses, inputs):
    """W = G^T dL (n, 6) mm for poses and their compliant inputs (n, 6) mm."""
    rigid, _, points, centre, *_ = _rigid(arrays, poses)
    ends = arrays["base"] + inputs[..., None] * arrays["directions"]
    change = np.sqrt(np.sum((points - ends) ** 2, axis=-1)) - arrays["lengths"]
    lines = _lines(arrays, rigid, points, centre)
    return np.einsum("nij,ni->nj", lines, change)


def _solve(design, poses, load, config, model, chunk=4096):
    """Compliant inverse inputs (n, 6) mm; ValueError where a solve fails."""
    out = []
    for k in range(0, len(poses), chunk):
        eq = equilibrium.solve_inverse(design, poses[k:k + chunk], load, config=config,
                                       model=model)
        bad = ~np.asarray(eq.converged)
        if np.any(bad):
            result = np.asarray(eq.result)[bad]
            first = int(np.flatnonzero(bad)[0]) + k
            raise ValueError(f"solve_inverse failed at {int(bad.sum())} of the region's sampled "
                             f"poses (first: {poses[first].tolist()}, "
                             f"{describe(Result(int(result[0])))}): the fit cannot cover this "
                             f"region; narrow it (Region.max_rotation, max_translation)")
        out.append(np.asarray(eq.inputs))
    return np.concatenate(out)


def _least_squares(basis, targets):
    """Coefficients (terms, 6) by least squares through a QR of the basis (n, terms)."""
    q, r = np.linalg.qr(basis)
    return np.linalg.solve(r, q.T @ targets)


def fit(design: Design, load=None, region: Region | None = None, degrees=(4, 5, 6, 7),
        samples: int = 20_000, validation: int = 4_000, tolerance: float = 5e-6, seed: int = 0,
        config: SolverConfig = SolverConfig(),  # noqa: B008 (frozen, hashable)
        model: BeamModel = BeamModel()) -> CorrectedIK:  # noqa: B008
    """Fits a corrected inverse to `equilibrium.solve_inverse` over a region of the workspace.

    Args:
        design: The mechanism (its rigid geometry and strokes, mm).
        load: Platform wrench [N, N*mm]; default the paper's 27 N along -z
            (`reference.paper_load`), the load it computed its corrected values for.
        region: `Region`; default every rigid input within the design's strokes, |rx|, |ry|,
            |rz| <= 1 deg.
        degrees: Candidate total degrees, ascending; the first whose validation max error is
            within `tolerance` is kept, else the one with the smallest.
        samples, validation: Solved poses for the least squares and for choosing the degree.
        tolerance: Target max error on the validation poses, mm.
        seed: Seed of the sampled poses.
        config, model: The solves' numerics and element theory (`solve_inverse`).

    Returns:
        CorrectedIK; its `info` holds the degree, errors (mm) and times (s).

    Raises:
        ValueError: for an empty region, or one where solve_inverse fails (names the pose).
    """
    region = Region() if region is None else region
    load = reference.paper_load() if load is None else np.asarray(load, np.float64)
    if load.shape != (6,) or not np.all(np.isfinite(load)):
        raise ValueError(f"load must be a finite wrench of shape (6,) [N, N*mm], got {load}")
    if samples < 1 or validation < 1:
        raise ValueError(f"samples ({samples}) and validation ({validation}) must be >= 1")
    rng = np.random.default_rng(seed)
    arrays = _region_arrays(design, region)
    arrays["lower"], arrays["upper"] = _fitted_box(arrays, region, rng)
    poses = sample_region(arrays, samples + validation, rng)
    t0 = time.perf_counter()
    inputs = _solve(design, poses, load, config, model)
    solve_time = time.perf_counter() - t0
    targets = _targets(arrays, poses, inputs)
    train, check = slice(0, samples), slice(samples, None)
    t0 = time.perf_counter()
    best, tried = None, []
    for degree in degrees:
        exponents = _exponents(degree)
        if len(exponents) > samples:
            break
        trial = dict(arrays, exponents=exponents)
        coefficients = _least_squares(_basis(trial, poses[train]), targets[train])
        trial["coefficients"] = coefficients
        fitted = _inputs_at(trial, poses[check], _basis(trial, poses[check]) @ coefficients)[0]
        error = float(np.max(np.abs(fitted - inputs[check])))
        tried.append({"degree": degree, "terms": len(exponents), "validation_max_mm": error})
        if best is None or error < best[0]:
            best = (error, degree, trial)
        if error <= tolerance:
            best = (error, degree, trial)
            break
    if best is None:
        raise ValueError(f"{samples} samples are fewer than the terms of degree {degrees[0]}")
    info = {"design_limb_length_mm": float(design.limb_length), "load_N_Nmm": load.tolist(),
            "degree": best[1], "terms": len(best[2]["exponents"]), "samples": samples,
            "validation": validation, "validation_max_mm": best[0], "tried": tried,
            "solve_time_s": solve_time, "least_squares_time_s": time.perf_counter() - t0,
            "seed": seed}
    return CorrectedIK(best[2], info)


# ---- C ---------------------------------------------------------------------------------------

def _c_array(values) -> str:
    values = np.asarray(values)
    if values.ndim == 1:
        return "{" + ", ".join(repr(float(v)) if values.dtype.kind == "f" else str(int(v))
                               for v in values) + "}"
    return "{\n    " + ",\n    ".join(_c_array(v) for v in values) + "}"


_C_BODY = r"""
static double hexaflex_cik_basis[HEXAFLEX_CIK_TERMS];

static int hexaflex_cik_status(const double pose[6], const double s[6], int real)
{
    int k;
    for (k = 0; k < 6; k++)
        if (!isfinite(pose[k])) return 1;
    for (k = 0; k < 3; k++)
        if (fabs(pose[3 + k]) > MAX_ROTATION[k]) return 2;
    for (k = 0; k < 3; k++)
        if (pose[k] < LOWER[k] || pose[k] > UPPER[k]) return 3;
    if (!real) return 4;
    for (k = 0; k < 6; k++)
        if (s[k] < STROKE_MIN || s[k] > STROKE_MAX) return 5;
    return 0;
}

static double hexaflex_cik_root(double b, double c, int *real)
{
    double disc = b * b - c, root, large;
    if (!(disc >= 0)) { *real = 0; return -b; }
    root = sqrt(disc);
    large = b + (b >= 0 ? root : -root);
    return large == 0 ? 0.0 : -c / large;
}

int hexaflex_cik(const double pose[6], double inputs[6])
{
    double cx = cos(pose[3]), cy = cos(pose[4]), cz = cos(pose[5]);
    double sx = sin(pose[3]), sy = sin(pose[4]), sz = sin(pose[5]);
    double R[3][3] = {{cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx},
                      {sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx},
                      {-sy, cy * sx, cy * cx}};
    double c[3] = {pose[0], pose[1], pose[2] + HOME_HEIGHT};
    double P[6][3], b[6], ww[6], s[6], G[6][7], T[6][HEXAFLEX_CIK_DEGREE + 1], W[6], x;
    int i, j, k, t, real = 1, status;
    for (i = 0; i < 6; i++) {
        double w[3];
        for (j = 0; j < 3; j++) {
            P[i][j] = c[j] + R[j][0] * PLATFORM[i][0] + R[j][1] * PLATFORM[i][1]
                      + R[j][2] * PLATFORM[i][2];
            w[j] = BASE[i][j] - P[i][j];
        }
        b[i] = DIRECTIONS[i][0] * w[0] + DIRECTIONS[i][1] * w[1] + DIRECTIONS[i][2] * w[2];
        ww[i] = w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
        s[i] = hexaflex_cik_root(b[i], ww[i] - LENGTHS[i] * LENGTHS[i], &real);
    }
    status = hexaflex_cik_status(pose, s, real);
    if (status) {
        for (i = 0; i < 6; i++) inputs[i] = NAN;
        return status;
    }
    /* The limbs' unit lines [u_i, (P_i - c) x u_i / r], stored transposed: G^T dL = W. */
    for (i = 0; i < 6; i++) {
        double u[3], arm[3], n;
        for (j = 0; j < 3; j++) u[j] = P[i][j] - (BASE[i][j] + s[i] * DIRECTIONS[i][j]);
        n = sqrt(u[0] * u[0] + u[1] * u[1] + u[2] * u[2]);
        for (j = 0; j < 3; j++) { u[j] /= n; arm[j] = P[i][j] - c[j]; }
        G[0][i] = u[0]; G[1][i] = u[1]; G[2][i] = u[2];
        G[3][i] = (arm[1] * u[2] - arm[2] * u[1]) / MOMENT_SCALE;
        G[4][i] = (arm[2] * u[0] - arm[0] * u[2]) / MOMENT_SCALE;
        G[5][i] = (arm[0] * u[1] - arm[1] * u[0]) / MOMENT_SCALE;
    }
    for (j = 0; j < 6; j++) {
        x = (2.0 * pose[j] - (LOWER[j] + UPPER[j])) / (UPPER[j] - LOWER[j]);
        T[j][0] = 1.0;
        if (HEXAFLEX_CIK_DEGREE > 0) T[j][1] = x;
        for (k = 2; k <= HEXAFLEX_CIK_DEGREE; k++) T[j][k] = 2.0 * x * T[j][k - 1] - T[j][k - 2];
    }
    hexaflex_cik_basis[0] = 1.0;
    for (t = 1; t < HEXAFLEX_CIK_TERMS; t++)
        hexaflex_cik_basis[t] = hexaflex_cik_basis[PARENT[t]] * T[COORD[t]][POWER[t]];
    {
        double w0 = 0, w1 = 0, w2 = 0, w3 = 0, w4 = 0, w5 = 0;
        for (t = 0; t < HEXAFLEX_CIK_TERMS; t++) {
            double e = hexaflex_cik_basis[t];
            const double *q = COEFFICIENTS[t];
            w0 += e * q[0]; w1 += e * q[1]; w2 += e * q[2];
            w3 += e * q[3]; w4 += e * q[4]; w5 += e * q[5];
        }
        W[0] = w0; W[1] = w1; W[2] = w2; W[3] = w3; W[4] = w4; W[5] = w5;
    }
    /* dL = G^-T W by Gaussian elimination with partial pivoting on [G^T | W]. */
    for (i = 0; i < 6; i++) G[i][6] = W[i];
    for (k = 0; k < 6; k++) {
        int p = k;
        for (i = k + 1; i < 6; i++) if (fabs(G[i][k]) > fabs(G[p][k])) p = i;
        if (p != k) for (j = k; j < 7; j++) { double h = G[k][j]; G[k][j] = G[p][j]; G[p][j] = h; }
        for (i = k + 1; i < 6; i++) {
            double f = G[i][k] / G[k][k];
            for (j = k; j < 7; j++) G[i][j] -= f * G[k][j];
        }
    }
    for (k = 5; k >= 0; k--) {
        double v = G[k][6];
        for (j = k + 1; j < 6; j++) v -= G[k][j] * W[j];
        W[k] = v / G[k][k];
    }
    for (i = 0; i < 6; i++) {
        double length = LENGTHS[i] + W[i];
        inputs[i] = hexaflex_cik_root(b[i], ww[i] - length * length, &real);
    }
    return 0;
}
"""


def _c_source(arrays) -> str:
    exponents = arrays["exponents"]
    parent, coord, power = [0], [0], [0]
    index = {tuple(e): t for t, e in enumerate(exponents.tolist())}
    for e in exponents.tolist()[1:]:
        j = max(k for k in range(6) if e[k])
        up = list(e)
        up[j] = 0
        parent.append(index[tuple(up)])
        coord.append(j)
        power.append(e[j])
    degree = int(exponents.max()) if exponents.size else 0
    head = (f"/* Corrected inverse kinematics of a hexaflex 6-PSS platform, generated by\n"
            f"   mechanism.realtime (degree {degree}, {len(exponents)} terms). C99, libm only.\n"
            "   int hexaflex_cik(const double pose[6], double inputs[6]): pose [x, y, z mm from\n"
            "   home, rx, ry, rz rad] -> slider inputs mm; returns 0 inside the fitted region,\n"
            "   else\n"
            "   " + "; ".join(f"{k} {v}" for k, v in STATUS.items() if k) + "\n"
            "   (inputs then NaN). Not thread-safe: one static basis buffer. */\n"
            "#include <math.h>\n\n"
            f"#define HEXAFLEX_CIK_TERMS {len(exponents)}\n"
            f"#define HEXAFLEX_CIK_DEGREE {degree}\n"
            f"static const double HOME_HEIGHT = {arrays['home_height']!r};   /* mm */\n"
            f"static const double MOMENT_SCALE = {arrays['moment_scale']!r};  /* mm */\n"
            f"static const double STROKE_MIN = {arrays['stroke_min']!r}, "
            f"STROKE_MAX = {arrays['stroke_max']!r};  /* mm */\n")
    tables = [("BASE[6][3]", arrays["base"], "mm"), ("DIRECTIONS[6][3]", arrays["directions"], ""),
              ("PLATFORM[6][3]", arrays["platform"], "mm"), ("LENGTHS[6]", arrays["lengths"], "mm"),
              ("MAX_ROTATION[3]", arrays["max_rotation"], "rad"),
              ("LOWER[6]", arrays["lower"], "mm, rad"), ("UPPER[6]", arrays["upper"], "mm, rad"),
              ("COEFFICIENTS[HEXAFLEX_CIK_TERMS][6]", arrays["coefficients"], "mm")]
    text = head + "".join(f"static const double {name} = {_c_array(v)};  /* {unit} */\n"
                          for name, v, unit in tables)
    text += "".join(f"static const unsigned {kind} {name}[HEXAFLEX_CIK_TERMS] = {_c_array(v)};\n"
                    for kind, name, v in (("short", "PARENT", parent), ("char", "COORD", coord),
                                          ("char", "POWER", power)))
    return text + _C_BODY
