"""Corrected inverse kinematics from a hexaflex corrected-IK file, in numpy alone: the evaluator
that `mechanism.bench.realtime` fits and ships (this file is what `CorrectedIK.write_evaluator`
writes; it imports nothing of hexaflex).

    arrays = load("cik.json")
    inputs, status = evaluate(arrays, poses)          # (n, 6) [mm, rad] -> (n, 6) mm, (n,)
    k = scalars(arrays)                                # once per file, for one-pose calls:
    inputs, code = evaluate_one(arrays, pose, k)       # a list of 6 mm (None outside), the code

Rigid IK with limb lengths L + dL, dL = G^-T W (G the rigid limbs' unit lines), W a Chebyshev
polynomial of the pose scaled onto its cell of the fitted box. Outside the region: NaN inputs
and a nonzero status (`STATUS`), never an extrapolation. Lengths in mm, angles in rad (pose
[x, y, z from home, rx, ry, rz], rotation Rz(rz) Ry(ry) Rx(rx)).
"""

import json
import math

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


def rotation_matrices(angles):
    """Rz(rz) Ry(ry) Rx(rx) for angles (n, 3) rad, shape (n, 3, 3)."""
    cx, cy, cz = np.cos(angles).T
    sx, sy, sz = np.sin(angles).T
    return np.stack([np.stack([cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx], -1),
                     np.stack([sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx], -1),
                     np.stack([-sy, cy * sx, cy * cx], -1)], -2)


def quadratic_root(b, c):
    """The root of s^2 + 2 b s + c = 0 that `kinematics.ik_one` takes, real where b^2 >= c."""
    disc = b * b - c
    real = disc >= 0
    root = np.sqrt(np.where(real, disc, 0.0))
    large = b + np.where(b >= 0, 1.0, -1.0) * root
    small = np.where(large == 0, 0.0, -c / np.where(large == 0, 1.0, large))
    return np.where(real, small, -b), real


def rigid_inputs(arrays, poses):
    """Rigid IK of poses (n, 6): inputs (n, 6) mm, real flags (n, 6), and the platform points
    (n, 6, 3), centres (n, 3) and w = B - P (n, 6, 3), b = a . w (n, 6) reused by the correction."""
    centre = poses[:, :3] + np.array([0.0, 0.0, arrays["home_height"]])
    turn = np.swapaxes(rotation_matrices(poses[:, 3:]), 1, 2)
    points = centre[:, None, :] + arrays["platform"] @ turn
    w = arrays["base"] - points
    b = np.sum(arrays["directions"] * w, axis=-1)
    ww = np.sum(w * w, axis=-1)
    inputs, real = quadratic_root(b, ww - arrays["lengths"] ** 2)
    return inputs, real, points, centre, w, b, ww


def status_codes(arrays, poses, inputs, real):
    """Status codes (n,) of poses (n, 6) and their rigid inputs (`STATUS`; the first that fails)."""
    finite = np.all(np.isfinite(poses), axis=1)
    safe = np.where(finite[:, None], poses, 0.0)
    checks = [finite,
              np.all(np.abs(safe[:, 3:]) <= arrays["max_rotation"], axis=1),
              np.all((safe[:, :3] >= arrays["lower"][:3]) & (safe[:, :3] <= arrays["upper"][:3]),
                     axis=1) & (arrays["covered"][cell_of(arrays, safe)[0]] != 0),
              np.all(real, axis=1),
              np.all((inputs >= arrays["stroke_min"]) & (inputs <= arrays["stroke_max"]), axis=1)]
    status = np.zeros(len(poses), np.int64)
    for code in range(len(checks), 0, -1):
        status = np.where(checks[code - 1], status, code)
    return status


def unit_lines(arrays, inputs, points, centre):
    """Rows [u_i, (P_i - c) x u_i / r] (n, 6, 6) of the rigid limbs' unit lines (|P_i - the
    slider end| is the limb length L_i at the rigid inputs: no norm taken)."""
    ends = arrays["base"] + inputs[..., None] * arrays["directions"]
    u = (points - ends) / arrays["lengths"][:, None]
    return np.concatenate([u, np.cross(points - centre[:, None, :], u) / arrays["moment_scale"]],
                          axis=-1)


def cell_of(arrays, poses):
    """Cell index (n,) of poses (n, 6) on the fitted box's translation grid (`cells` per axis)
    and the pose scaled onto its cell (n, 6), each coordinate in [-1, 1]."""
    lower, upper, cells = arrays["lower"], arrays["upper"], arrays["cells"]
    x = (2.0 * poses - (lower + upper)) / (upper - lower)
    index = np.clip(np.floor((x[:, :3] + 1.0) * (0.5 * cells)).astype(np.int64), 0, cells - 1)
    local = np.concatenate([(x[:, :3] + 1.0) * cells - (2.0 * index + 1.0), x[:, 3:]], axis=1)
    return (index[:, 0] * cells[1] + index[:, 1]) * cells[2] + index[:, 2], local


def chebyshev_basis(arrays, x):
    """Chebyshev product basis (n, terms) at scaled coordinates x (n, 6) (`cell_of`)."""
    exponents = arrays["exponents"]
    degree = int(exponents.max()) if exponents.size else 0
    table = [np.ones_like(x), x]
    for _ in range(2, degree + 1):
        table.append(2.0 * x * table[-1] - table[-2])
    table = np.stack(table[:degree + 1], axis=-1)          # (n, 6, degree + 1)
    out = table[:, 0, exponents[:, 0]]
    for j in range(1, 6):
        out = out * table[:, j, exponents[:, j]]
    return out


def polynomial(arrays, poses):
    """The fitted W (n, 6) mm at poses (n, 6) inside the box, each from its cell's polynomial."""
    cell, x = cell_of(arrays, poses)
    out = np.empty((len(poses), 6))
    for c in np.unique(cell):
        at = cell == c
        out[at] = chebyshev_basis(arrays, x[at]) @ arrays["coefficients"][c].T
    return out


def inputs_at(arrays, poses, targets):
    """Slider inputs (n, 6) mm from fitted targets W (n, 6) mm: dL = G^-T W, then the rigid root
    with limb lengths L + dL. Also returns the rigid inputs and real flags."""
    rigid, real, points, centre, w, b, ww = rigid_inputs(arrays, poses)
    lines = unit_lines(arrays, rigid, points, centre)
    change = np.linalg.solve(np.swapaxes(lines, 1, 2), targets[..., None])[..., 0]
    inputs, _ = quadratic_root(b, ww - (arrays["lengths"] + change) ** 2)
    return inputs, rigid, real


def evaluate(arrays, poses):
    """Corrected inputs (n, 6) mm, NaN outside the region, and status codes (n,), poses (n, 6)."""
    poses = np.atleast_2d(np.asarray(poses, np.float64))
    safe = np.where(np.isfinite(poses), poses, 0.0)
    rigid, real = rigid_inputs(arrays, safe)[:2]
    status = status_codes(arrays, poses, rigid, real)
    inside = status == 0
    inputs = np.full(poses.shape, np.nan)
    if np.any(inside):
        at = safe[inside]
        inputs[inside] = inputs_at(arrays, at, polynomial(arrays, at))[0]
    return inputs, status


def scalars(arrays):
    """Plain-Python copies of the arrays `evaluate_one` reads: compute them once per file and pass
    them to every one-pose call (`evaluate_one(arrays, pose, k)`); nothing is stored in `arrays`."""
    lower, upper = arrays["lower"].tolist(), arrays["upper"].tolist()
    return {"base": arrays["base"].tolist(), "directions": arrays["directions"].tolist(),
            "platform": arrays["platform"].tolist(), "lengths": arrays["lengths"].tolist(),
            "rotation": arrays["max_rotation"].tolist(), "lower": lower, "upper": upper,
            "mid": [lower[j] + upper[j] for j in range(6)],
            "span": [upper[j] - lower[j] for j in range(6)],
            "cells": arrays["cells"].tolist(), "covered": arrays["covered"].tolist(),
            "limbs": [(*m, *b, *a, length * length, 1.0 / length) for m, b, a, length in zip(
                arrays["platform"].tolist(), arrays["base"].tolist(),
                arrays["directions"].tolist(), arrays["lengths"].tolist(), strict=True)],
            **split_basis(arrays["exponents"]), "degree": int(arrays["exponents"].max())}


def rigid_one(arrays, pose, k=None):
    """Status code of one pose (a sequence of 6 floats [mm, rad]) and, inside the region, what
    the correction reuses: (b_i, |w_i|^2, unit-line rows (flat, 36)) of the rigid limbs, the
    cell and the scaled coordinates (`cell_one`), Python floats (unrolled: numpy calls on (3,)
    arrays cost more than the arithmetic)."""
    k = scalars(arrays) if k is None else k
    x, y, z, rx, ry, rz = pose.tolist() if hasattr(pose, "tolist") else (float(v) for v in pose)
    if not (x - x == 0 and y - y == 0 and z - z == 0 and rx - rx == 0 and ry - ry == 0
            and rz - rz == 0):
        return 1, None
    turn = k["rotation"]
    if abs(rx) > turn[0] or abs(ry) > turn[1] or abs(rz) > turn[2]:
        return 2, None
    lo, hi = k["lower"], k["upper"]
    if not (lo[0] <= x <= hi[0] and lo[1] <= y <= hi[1] and lo[2] <= z <= hi[2]):
        return 3, None
    cell, local = cell_one(k, (x, y, z, rx, ry, rz))
    if not k["covered"][cell]:
        return 3, None
    cx, cy, cz, sx, sy, sz = (math.cos(rx), math.cos(ry), math.cos(rz), math.sin(rx),
                              math.sin(ry), math.sin(rz))
    r00, r01, r02 = cz * cy, cz * sy * sx - sz * cx, cz * sy * cx + sz * sx
    r10, r11, r12 = sz * cy, sz * sy * sx + cz * cx, sz * sy * cx - cz * sx
    r20, r21, r22 = -sy, cy * sx, cy * cx
    z = z + arrays["home_height"]
    smin, smax, scale = arrays["stroke_min"], arrays["stroke_max"], arrays["moment_scale"]
    bs, wws, lines, inside = [], [], [], True
    for m0, m1, m2, b0, b1, b2, a0, a1, a2, square, n in k["limbs"]:
        d0 = r00 * m0 + r01 * m1 + r02 * m2                 # P_i - c
        d1 = r10 * m0 + r11 * m1 + r12 * m2
        d2 = r20 * m0 + r21 * m1 + r22 * m2
        w0, w1, w2 = b0 - x - d0, b1 - y - d1, b2 - z - d2
        b = a0 * w0 + a1 * w1 + a2 * w2
        cc = w0 * w0 + w1 * w1 + w2 * w2 - square
        disc = b * b - cc
        if not disc >= 0:
            return 4, None
        large = b + math.sqrt(disc) if b >= 0 else b - math.sqrt(disc)
        s = 0.0 if large == 0 else -cc / large
        inside = inside and smin <= s <= smax
        u0, u1, u2 = -w0 - s * a0, -w1 - s * a1, -w2 - s * a2
        u0, u1, u2 = u0 * n, u1 * n, u2 * n
        lines.extend((u0, u1, u2, (d1 * u2 - d2 * u1) / scale, (d2 * u0 - d0 * u2) / scale,
                      (d0 * u1 - d1 * u0) / scale))
        bs.append(b)
        wws.append(cc + square)
    if not inside:
        return 5, None
    return 0, (bs, wws, lines, cell, local)


def cell_one(k, pose):
    """`cell_of` for one pose (Python floats): cell index, scaled coordinates (list of 6)."""
    x = [(2.0 * pose[j] - k["mid"][j]) / k["span"][j] for j in range(6)]
    n = k["cells"]
    index = [min(max(int(math.floor((x[j] + 1.0) * (0.5 * n[j]))), 0), n[j] - 1)
             for j in range(3)]
    local = [(x[j] + 1.0) * n[j] - (2.0 * index[j] + 1.0) for j in range(3)] + x[3:]
    return (index[0] * n[1] + index[1]) * n[2] + index[2], local


def split_basis(exponents):
    """Index tables of `evaluate_one`'s basis. The terms run over rotation parts r (graded),
    each with a prefix of the graded translation parts t: term = R_r T_t, R_r and T_t products
    of three Chebyshev values, gathered from the (3, degree + 1) tables by `rotation_parts`,
    `translation_parts` (flat indices) and combined by `left` (t) and `right` (r), or as
    `flat` indices into their outer product (rotation x translation)."""
    degree = int(exponents.max()) if exponents.size else 0
    terms = exponents.tolist()
    translation = list(dict.fromkeys(tuple(e[:3]) for e in terms))
    rotation = list(dict.fromkeys(tuple(e[3:]) for e in terms))
    tw, rw = ({q: n for n, q in enumerate(parts)} for parts in (translation, rotation))
    flat = [[[j * (degree + 1) + q[j] for q in parts] for j in range(3)]
            for parts in (translation, rotation)]
    counts = [sum(1 for e in terms if tuple(e[3:]) == r) for r in rotation]
    return {"translation_parts": np.array(flat[0]), "rotation_parts": np.array(flat[1]),
            "left": np.array([tw[tuple(e[:3])] for e in terms]),
            "right": np.array([rw[tuple(e[3:])] for e in terms]), "counts": counts,
            "flat": np.array([rw[tuple(e[3:])] * len(translation) + tw[tuple(e[:3])]
                              for e in terms], np.int64),
            "translation_exponents": np.array(translation, np.int64).reshape(-1, 3),
            "rotation_exponents": np.array(rotation, np.int64).reshape(-1, 3)}


def evaluate_one(arrays, pose, k=None):
    """Corrected inputs (list of 6, mm; None outside the region) and the status code of one pose
    (a sequence of 6 floats [mm, rad]): the arithmetic of `evaluate`, in Python floats where
    numpy's call overhead on (6,) arrays would dominate."""
    k = scalars(arrays) if k is None else k
    status, rigid = rigid_one(arrays, pose, k)
    if status:
        return None, status
    bs, wws, lines, cell, local = rigid
    degree = k["degree"]
    table = []
    for t in local:
        row = [1.0, t]
        for _ in range(2, degree + 1):
            row.append(2.0 * t * row[-1] - row[-2])
        table.extend(row[:degree + 1])
    table = np.array(table).reshape(6, degree + 1)       # flat lists convert fastest
    half = np.take(table[:3], k["translation_parts"])   # (3, parts): x, y, z factors
    translation = half[0] * half[1] * half[2]
    half = np.take(table[3:], k["rotation_parts"])
    rotation = half[0] * half[1] * half[2]
    basis = np.outer(rotation, translation).take(k["flat"])
    change = np.linalg.solve(np.array(lines).reshape(6, 6).T, arrays["coefficients"][cell] @ basis)
    change = change.tolist()
    out = []
    for i in range(6):
        length = k["lengths"][i] + change[i]
        b, cc = bs[i], wws[i] - length * length
        large = b + math.copysign(math.sqrt(b * b - cc), 1.0 if b >= 0 else -1.0)
        out.append(0.0 if large == 0 else -cc / large)
    return out, 0


ARRAY_FIELDS = ("base", "directions", "platform", "lengths", "max_rotation", "lower", "upper",
                 "cells", "covered", "exponents", "coefficients")
INTEGER_FIELDS = ("cells", "covered", "exponents")


def arrays_from_json(data):
    """The evaluator's arrays from a saved file's dict (`CorrectedIK.save`)."""
    if data.get("format") != FORMAT:
        raise ValueError(f"not a corrected-IK file: format {data.get('format')!r}")
    fields = ("home_height", "moment_scale", "stroke_min", "stroke_max")
    arrays = {k: float(data[k]) for k in fields}
    for k in ARRAY_FIELDS:
        arrays[k] = np.asarray(data[k]["value"], np.int64 if k in INTEGER_FIELDS else np.float64)
    return arrays


def load(path) -> dict:
    """The evaluator arrays of a saved corrected-IK JSON file."""
    with open(path) as f:
        return arrays_from_json(json.load(f))
