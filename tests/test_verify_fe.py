"""The FE verification run (`python -m experiments.verify_fe`), its quick variant on OpenSees
alone (the CalculiX path is tested in test_fe). Reference: fixed bars (error ratio <= 1e-3
of the platform radius, OpenSees' deflection within 0.1 %), not our own outputs."""

import json

import pytest
from helpers import need_fe_code, run_experiment

from mechanism import fe


@pytest.mark.slow
def test_quick_run_writes_table3_and_meets_the_bars(tmp_path):
    need_fe_code(fe.opensees_available(), "openseespy (with libblas3/liblapack3)")
    run_experiment("verify_fe", "--quick", "--codes", "opensees", "--out", tmp_path)
    summary = json.loads((tmp_path / "summary.json").read_text())
    rows = json.loads((tmp_path / "table3.json").read_text())
    keys = {"structure", "pose", "load_N", "code", "inputs_kind", "achieved", "error",
            "max_error_ratio"}
    assert len(rows) == 4 and all(keys <= set(r) for r in rows)
    ours = [r["max_error_ratio"] for r in rows if r["inputs_kind"] == "hexaflex"]
    rigid = [r["max_error_ratio"] for r in rows if r["inputs_kind"] == "rigid"]
    assert max(ours) <= 1e-3 and min(rigid) > 1e-3   # the correction removes the error
    assert summary["fe_inverse_all_within"] and all(summary["bars"].values())
    assert summary["deflection_max_rel_diff"]["a"]["opensees"] <= 1e-3
    assert (tmp_path / "verify_fe.png").stat().st_size > 0
