"""The seed paper's published numbers (Tables I-III), as shipped with the package.

Source: Yun & Li, "Comparison of Two Kinds of Large Displacement Precision Parallel Mechanisms for
Micro/nano Positioning Applications", Tables I-III, transcribed to `data/paper_tables.json`
(units: mm, degrees, N, MPa). These are reference values to compare with, never model outputs.
"""

import functools
import json
from importlib import resources

import numpy as np


@functools.cache
def _load():
    with resources.files(__package__).joinpath("data/paper_tables.json").open() as f:
        return json.load(f)


def paper_tables() -> dict:
    """The transcribed tables as a dict (a fresh deep copy on every call)."""
    return json.loads(json.dumps(_load()))


def paper_load() -> np.ndarray:
    """The paper's platform load (Section IV: 27 N along -z at the platform centre), from the
    transcribed `load_N` and `load_direction`.

    Returns:
        numpy float64 array of shape `(6,)`, a fresh copy on every call: the wrench at the
        platform centre [fx, fy, fz in N, mx, my, mz in N mm], [0, 0, -27, 0, 0, 0].
    """
    tables = _load()
    force = float(tables["load_N"]) * np.asarray(tables["load_direction"], np.float64)
    return np.concatenate([force, np.zeros(3)])


def table2_rows() -> list[dict]:
    """Table II as flat rows {"structure", "pose_printed", "pose" (mm, deg), "corrected",
    "input", "rigid"} with rigid = input - corrected (mm), the paper's own decomposition."""
    rows = []
    for entry in _load()["table2"]:
        for structure in ("a", "b"):
            corrected = entry[structure]["corrected"]
            inputs = entry[structure]["input"]
            rows.append({
                "structure": structure,
                "pose_printed": list(entry["pose_printed"]),
                "pose": list(entry["pose"]),
                "corrected": list(corrected),
                "input": list(inputs),
                "rigid": [round(i - c, 4) for i, c in zip(inputs, corrected, strict=True)],
            })
    return rows
