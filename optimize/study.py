"""The full optimisation study's committed results, shipped with the package (`data/`).

`python -m experiments.optimize_layout` (the full run, 2 CPU cores) chose `gradient_03`, the
largest stress-limited workspace with a max correction no larger than (b)'s, and re-scored its 37
designs (12 gradient-sweep points, 24 NSGA-II, 1 CMA-ES) with the fine estimator. The design
(`data/optimised.json`) and those rows (`data/pareto.json`) are read by `experiments.micro_stage`,
the notebooks and the tests through `committed_study()`, from wherever they run.
"""

import json
import pathlib
from typing import NamedTuple

from mechanism.design import Design
from mechanism.design_file import load_design


DATA = pathlib.Path(__file__).with_name("data")


class Study(NamedTuple):
    """The committed study.

    Attributes:
        design: The chosen design (`gradient_03`).
        front: One dict per re-scored design: "method" ("gradient", "nsga2", "cmaes"),
            "design_file" (the run's own file name), "workspace_mm3", "max_correction_mm",
            "rms_correction_mm", "max_hinge_stress_MPa", "min_stiffness" (N/mm) and "feasible",
            all at the fine estimator.
    """

    design: Design
    front: list


def committed_study(buildable: bool = False) -> Study:
    """The full study's chosen design and its re-scored front (`Study`), read afresh.

    `buildable`: the buildable-design study's instead (`optimize_layout --buildable`, the full
    plan of 2026-12-24: every constraint, clearances and the first frequency included, within the
    bounds from making, each row certified over its whole workspace, `optimize.certify`;
    `data/buildable.json`, goal 1's design: 4.36 x (b)'s workspace at 0.96 x its correction;
    `data/buildable_pareto.json`), whose rows also name their "active_constraints", hold the
    clearances ("clearance_*_mm"), the certified first frequency ("first_frequency_Hz"), the
    certified margins ("certified_margins", "certified_margin", "certified_worst"), "feasible"
    (certified) and "fine_feasible", and end with (a)'s and (b)'s ("method" "paper (a)",
    "paper (b)"). Goal 2's design (1.80 x (b)'s workspace at 0.44 x its correction) is
    `data/buildable_precise.json` (`precise_design`)."""
    if buildable:
        return Study(load_design(DATA / "buildable.json"),
                     json.loads((DATA / "buildable_pareto.json").read_text()))
    return Study(load_design(DATA / "optimised.json"),
                 json.loads((DATA / "pareto.json").read_text()))


def precise_design() -> Design:
    """The buildable study's goal-2 design (`data/buildable_precise.json`): the least certified
    max correction at a workspace no smaller than (b)'s, 0.437 x (b)'s correction at 1.80 x its
    workspace."""
    return load_design(DATA / "buildable_precise.json")


def life_design() -> Design:
    """The buildable study under a fatigue life and a payload capacity
    (`optimize_layout --buildable --life 1e9 --capacity 3`, 6 points, 2026-12-24;
    `data/buildable_life.json`): the largest certified fatigue-limited workspace (1e9 cycles) at a
    max correction no larger than (b)'s in its own, 174.4 mm^3 (4.30 x (b)'s 40.6) at 6.75 um
    (0.68 x (b)'s 9.97), every checking pose carrying 3 x the 27 N within the allowable."""
    return load_design(DATA / "buildable_life.json")
