import json

from experiments import reproduce_paper


def test_reproduce_paper_writes_its_files(tmp_path):
    results = reproduce_paper.main(["--out", str(tmp_path), "--mc-samples", "250000"])
    rows = json.loads((tmp_path / "table2_rigid.json").read_text())
    assert len(rows) == 12 and {"structure", "pose", "inputs"} <= set(rows[0])
    assert rows[6]["pose"] == [0, 2, 0, 0, 0, 1]  # the fourth pose as read, not as printed
    assert max(r["max_abs_diff_mm"] for r in rows) < 1e-4  # against the paper's Table II
    ws = json.loads((tmp_path / "workspace.json").read_text())
    assert ws["b"]["volume_mm3"] > ws["a"]["volume_mm3"] > 0
    assert abs(ws["a"]["relative_difference"]) < 0.02
    assert (tmp_path / "workspace.png").stat().st_size > 10_000
    assert results["workspace"] == ws
