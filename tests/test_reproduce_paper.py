import json

import pytest
from helpers import documented_parameters, have_fe_code, run_experiment

from mechanism import fe


@pytest.mark.slow
def test_reproduce_paper_writes_its_files(tmp_path):
    run_experiment("reproduce_paper", "--out", tmp_path, "--mc-samples", 250000,
                   "--skip-mesh-study")
    rows = json.loads((tmp_path / "table2_rigid.json").read_text())
    assert len(rows) == 12 and {"structure", "pose", "inputs"} <= set(rows[0])
    assert rows[6]["pose"] == [0, 2, 0, 0, 0, 1]  # the fourth pose as read, not as printed
    assert max(r["max_abs_diff_mm"] for r in rows) < 1e-4  # against the paper's Table II
    ws = json.loads((tmp_path / "workspace.json").read_text())
    assert ws["b"]["volume_mm3"] > ws["a"]["volume_mm3"] > 0
    assert abs(ws["a"]["relative_difference"]) < 0.02
    assert (tmp_path / "workspace.png").stat().st_size > 10_000

    table2 = json.loads((tmp_path / "table2.json").read_text())
    assert len(table2) == 24 and all(r["converged"] for r in table2)
    keys = {"structure", "pose", "load_N", "rigid", "inputs", "corrected", "paper_corrected",
            "converged", "max_hinge_stress_MPa"}
    assert keys <= set(table2[0])
    defl = json.loads((tmp_path / "deflection.json").read_text())
    assert defl["a"]["nonlinear_mm"][0] == 0.0 and defl["a"]["nonlinear_mm"][-1] < 0
    assert (tmp_path / "deflection.png").stat().st_size > 10_000
    stiffness = json.loads((tmp_path / "stiffness.json").read_text())
    assert stiffness["b"]["converged"] and stiffness["b"]["matrix"][2][2] > 0


@pytest.mark.slow
@pytest.mark.heavy
def test_benchmark_small_variant(tmp_path):
    # 8 poses, the batch size of most of the suite's solves (their programs are shared), for the
    # timings and for the gradient and its central differences (2 x 35 objectives)
    run_experiment("benchmark", "--out", tmp_path, "--batch", 8, "--singles", 3,
                   "--hinge-elements", 2, "--strut-elements", 1, "--grad-poses", 8,
                   "--opensees-poses", 1, "--no-first-call", "--no-progress")
    saved = json.loads((tmp_path / "benchmark.json").read_text())
    for key in ("mesh", "forward_ms_single", "forward_ms_batched", "inverse_ms_single",
                "inverse_ms_batched", "compile_s", "modes_ms_single", "modes_ms_batched"):
        assert key in saved
    assert saved["modes_ms_single"] > 0 and saved["modes_ms_batched"] > 0
    assert saved["inverse_ms_single"] > 0 and saved["compile_s"] > 0
    assert saved["mesh"]["elements_per_hinge"] == 2
    # The gradient timing ran (on its 8 poses), over every float parameter of a Design: as many
    # as the docstrings of Design and Material document (`helpers.documented_parameters`).
    assert saved["n_params"] == sum(documented_parameters().values())
    assert saved["grad_over_forward"] > 0 and saved["fd_speedup"] > 0
    assert saved["gradient"]["fd_max_rel_diff"] < 1e-5
    # The OpenSees timing where openseespy is installed (required in CI: HEXAFLEX_REQUIRE_FE=1)
    if have_fe_code(fe.opensees_available(), "openseespy (with libblas3/liblapack3)"):
        assert saved["opensees_all_converged"] and saved["speedup_vs_opensees"] > 0
    else:
        assert saved["opensees_inverse_ms"] is None
