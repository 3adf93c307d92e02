"""Corrected inverse kinematics from a hexaflex corrected-IK file, in numpy alone: the evaluator
that `mechanism.bench.realtime` fits and ships (this file is what `CorrectedIK.write_evaluator`
writes; it imports nothing of hexaflex).

    arrays = load("cik.json")
    inputs, status = evaluate(arrays, poses)          # (n, 6) [mm, rad] -> (n, 6) mm, (n,)
    inputs, code = evaluate_one(arrays, pose)          # (6,) -> a list of 6 mm (None outside)

Rigid IK with limb lengths L + dL, dL = G^-T W (G the rigid limbs' unit lines), W a Chebyshev
polynomial of the pose scaled onto its cell of the fitted box. Outside the region: NaN inputs
and a nonzero status (`STATUS`), never an extrapolation. Lengths in mm, angles in rad (pose
[x, y, z from home, rx, ry, rz], rotation Rz(rz) Ry(ry) Rx(rx)). One pose and many run the
same code (a batch of one): it is written for few numpy calls, so that one pose costs about as
many calls as a batch.
"""

import json

import numpy as np


FORMAT = "hexaflex.realtime.corrected_ik/2"

STATUS = {0: "ok", 1: "non-finite pose", 2: "orientation beyond the region's max_rotation",
          3: "translation beyond the fitted box (or in a cell it had no samples in)",
          4: "rigid IK has no real solution",
          5: "a rigid slider input beyond the region's strokes"}
"""Status codes of `CorrectedIK.evaluate` and the generated C function (0: inside the region)."""

ARRAY_FIELDS = ("base", "directions", "platform", "lengths", "max_rotation", "lower", "upper",
                 "cells", "covered", "exponents", "coefficients")
INTEGER_FIELDS = ("cells", "covered", "exponents")


def _axis_rotations():
    """Constant parts of the three axis rotations: R_k(t) = E_k + cos t P_k + sin t K_k, each
    (3, 3, 3) over k (x, y, z)."""
    e, p, k = np.zeros((3, 3, 3)), np.zeros((3, 3, 3)), np.zeros((3, 3, 3))
    for axis, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):
        e[axis, axis, axis] = 1.0
        p[axis] = np.eye(3) - e[axis]
        k[axis, j, i], k[axis, i, j] = 1.0, -1.0
    return e, p, k


_AXES = _axis_rotations()


def rotation_matrices(angles):
    """Rz(rz) Ry(ry) Rx(rx) for angles (n, 3) rad, shape (n, 3, 3)."""
    e, p, k = _AXES
    m = e + np.cos(angles)[..., None, None] * p + np.sin(angles)[..., None, None] * k
    return m[:, 2] @ m[:, 1] @ m[:, 0]


def quadratic_root(b, c):
    """The root of s^2 + 2 b s + c = 0 that `kinematics.ik_one` takes, real where b^2 >= c."""
    disc = b * b - c
    root = np.sqrt(np.maximum(disc, 0.0))
    large = b + np.where(b >= 0, root, -root)
    return np.where(disc >= 0, -c / np.where(large == 0, np.inf, large), -b), disc >= 0


def rigid_inputs(arrays, poses):
    """Rigid IK of poses (n, 6): inputs (n, 6) mm, real flags (n, 6), and the platform points
    (n, 6, 3), centres (n, 3) and w = B - P (n, 6, 3), b = a . w (n, 6), |w|^2 (n, 6) reused by
    the correction."""
    centre = poses[:, :3] + np.array([0.0, 0.0, arrays["home_height"]])
    points = centre[:, None, :] + arrays["platform"] @ np.swapaxes(
        rotation_matrices(poses[:, 3:]), 1, 2)
    w = arrays["base"] - points
    b = np.einsum("ij,nij->ni", arrays["directions"], w)
    ww = np.einsum("nij,nij->ni", w, w)
    inputs, real = quadratic_root(b, ww - arrays["lengths"] ** 2)
    return inputs, real, points, centre, w, b, ww


def status_codes(arrays, poses, inputs, real, cell=None):
    """Status codes (n,) of poses (n, 6) and their rigid inputs (`STATUS`; the first that fails).
    `cell`: the poses' cells (`cell_of`), computed where not given."""
    finite = np.isfinite(poses)
    safe = poses if finite.all() else np.where(finite, poses, 0.0)
    cell = cell_of(arrays, safe)[0] if cell is None else cell
    # every check a column, in the order of the codes: the first failing column names the code
    fails = np.concatenate([~finite, np.abs(safe[:, 3:]) > arrays["max_rotation"],
                            safe[:, :3] < arrays["lower"][:3], safe[:, :3] > arrays["upper"][:3],
                            (arrays["covered"][cell] == 0)[:, None], ~real,
                            inputs < arrays["stroke_min"], inputs > arrays["stroke_max"]], axis=1)
    first = fails.argmax(axis=1)
    return np.where(fails[np.arange(len(first)), first], _CODE_OF_COLUMN[first], 0)


_CODE_OF_COLUMN = np.repeat(np.arange(1, 6), [6, 3, 7, 6, 12])


def status_of(arrays, poses):
    """Status codes (n,) of poses (n, 6) [mm, rad] (`STATUS`): 0 inside the region."""
    poses = np.atleast_2d(np.asarray(poses, np.float64))
    safe = np.where(np.isfinite(poses), poses, 0.0)
    return status_codes(arrays, poses, *rigid_inputs(arrays, safe)[:2])


def unit_lines(arrays, inputs, points, centre):
    """Rows [u_i, (P_i - c) x u_i / r] (n, 6, 6) of the rigid limbs' unit lines (|P_i - the
    slider end| is the limb length L_i at the rigid inputs: no norm taken)."""
    u = (points - arrays["base"] - inputs[..., None] * arrays["directions"]) / arrays[
        "lengths"][:, None]
    d = (points - centre[:, None, :]) / arrays["moment_scale"]
    turn, back = [1, 2, 0], [2, 0, 1]
    return np.concatenate([u, d.take(turn, axis=-1) * u.take(back, axis=-1)
                           - d.take(back, axis=-1) * u.take(turn, axis=-1)], axis=-1)


def cell_of(arrays, poses):
    """Cell index (n,) of poses (n, 6) on the fitted box's translation grid (`cells` per axis)
    and the pose scaled onto its cell (n, 6), each coordinate in [-1, 1]."""
    lower, upper, cells = arrays["lower"], arrays["upper"], arrays["cells"]
    x = (2.0 * poses - (lower + upper)) / (upper - lower)
    t = (x[:, :3] + 1.0) * (0.5 * cells)                  # [0, cells] along each axis
    index = np.minimum(np.maximum(np.floor(t).astype(np.int64), 0), cells - 1)
    local = np.concatenate([2.0 * (t - index) - 1.0, x[:, 3:]], axis=1)
    return index @ np.array([cells[1] * cells[2], cells[2], 1]), local


def basis_index(exponents):
    """The columns of each term's six Chebyshev factors in `chebyshev_basis`'s table, (6, terms),
    and the degree: constants of a file (`prepared` keeps them with its arrays)."""
    degree = int(exponents.max()) if exponents.size else 0
    return np.multiply(exponents.T, 1, order="C") + (degree + 1) * np.arange(6)[:, None], degree


def prepared(arrays) -> dict:
    """A copy of the evaluator's arrays with the constants the evaluation derives from them
    (`basis_index`), computed once: `load` returns such a copy (the given dict is not changed)."""
    index, degree = basis_index(arrays["exponents"])
    return {**arrays, "basis_index": index, "basis_degree": degree}


def chebyshev_basis(arrays, x):
    """Chebyshev product basis (n, terms) at scaled coordinates x (n, 6) in [-1, 1] (`cell_of`):
    T_k(x) = cos(k arccos x), the product over the six coordinates of T_e(x_j), e the term's
    exponents."""
    if "basis_index" in arrays:
        index, degree = arrays["basis_index"], arrays["basis_degree"]
    else:
        index, degree = basis_index(arrays["exponents"])
    angle = np.arccos(np.minimum(np.maximum(x, -1.0), 1.0))
    table = np.cos(angle[..., None] * np.arange(degree + 1)).reshape(len(x), -1)   # 6 (d + 1)
    out = table.take(index[0], axis=1)
    for j in range(1, 6):
        out *= table.take(index[j], axis=1)
    return out


def polynomial(arrays, poses, cells=None):
    """The fitted W (n, 6) mm at poses (n, 6) inside the box, each from its cell's polynomial
    (`cells`, `cell_of` of the poses, computed where not given)."""
    cell, x = cell_of(arrays, poses) if cells is None else cells
    if len(cell) == 1:
        return chebyshev_basis(arrays, x) @ arrays["coefficients"][cell[0]].T
    out = np.empty((len(poses), 6))
    for c in np.unique(cell):
        at = cell == c
        out[at] = chebyshev_basis(arrays, x[at]) @ arrays["coefficients"][c].T
    return out


def corrected_inputs(arrays, targets, rigid):
    """Slider inputs (n, 6) mm from fitted targets W (n, 6) mm and the poses' `rigid_inputs`:
    dL = G^-T W, then the rigid root with limb lengths L + dL."""
    inputs, _, points, centre, _, b, ww = rigid
    lines = unit_lines(arrays, inputs, points, centre)
    change = np.linalg.solve(np.swapaxes(lines, 1, 2), targets[..., None])[..., 0]
    return quadratic_root(b, ww - (arrays["lengths"] + change) ** 2)[0]


def inputs_at(arrays, poses, targets):
    """Slider inputs (n, 6) mm of poses (n, 6) from fitted targets W (n, 6) mm
    (`corrected_inputs`); also returns the rigid inputs and real flags."""
    rigid = rigid_inputs(arrays, poses)
    return corrected_inputs(arrays, targets, rigid), rigid[0], rigid[1]


def evaluate(arrays, poses):
    """Corrected inputs (n, 6) mm, NaN outside the region, and status codes (n,), poses (n, 6)."""
    poses = np.atleast_2d(np.asarray(poses, np.float64))
    finite = np.isfinite(poses)
    safe = poses if finite.all() else np.where(finite, poses, 0.0)
    rigid = rigid_inputs(arrays, safe)
    cells = cell_of(arrays, safe)
    status = status_codes(arrays, poses, rigid[0], rigid[1], cells[0])
    inside = status == 0
    if inside.all():
        return corrected_inputs(arrays, polynomial(arrays, safe, cells), rigid), status
    inputs = np.full(poses.shape, np.nan)
    if inside.any():
        part = tuple(v[inside] for v in rigid)
        inputs[inside] = corrected_inputs(arrays, polynomial(
            arrays, safe[inside], (cells[0][inside], cells[1][inside])), part)
    return inputs, status


def evaluate_one(arrays, pose):
    """Corrected inputs (a list of 6, mm; None outside the region) and the status code (int) of
    one pose (a sequence of 6 floats [mm, rad]): `evaluate` of a batch of one."""
    inputs, status = evaluate(arrays, np.asarray(pose, np.float64).reshape(1, 6))
    return (None, int(status[0])) if status[0] else (inputs[0].tolist(), 0)


def arrays_from_json(data):
    """The evaluator's arrays from a saved file's dict (`CorrectedIK.save`)."""
    if data.get("format") != FORMAT:
        raise ValueError(f"not a corrected-IK file: format {data.get('format')!r}")
    fields = ("home_height", "moment_scale", "stroke_min", "stroke_max")
    arrays = {k: float(data[k]) for k in fields}
    for k in ARRAY_FIELDS:
        arrays[k] = np.asarray(data[k]["value"], np.int64 if k in INTEGER_FIELDS else np.float64)
    return prepared(arrays)


def load(path) -> dict:
    """The evaluator arrays of a saved corrected-IK JSON file."""
    with open(path) as f:
        return arrays_from_json(json.load(f))
