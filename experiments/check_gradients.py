"""Implicit derivatives against central finite differences on random designs.

Run `python -m experiments.check_gradients [--cases 10] [--quick] [--seed N]
[--out results/gradients]`.
For each random (design, pose, load) case it checks, per parameter group (every float leaf of the
design, the pose, the inputs, the load), the derivatives of the forward-solve pose, the inverse
solve's corrected inputs, the peak hinge stress, the platform stiffness and the rigid workspace
volume with `mechanism.core.gradcheck` (2nd/4th-order central differences, steps 1e-2 .. 1e-6
relative), and writes `report.json` with the worst relative error per quantity and group.
"""

import json
import pathlib
import sys
import time

import mechanism as mech
from mechanism.analysis.derivative_cases import (
    BAR,
    FLOOR,
    TOL,
    cases,
    check_mechanism,
    check_workspace,
)
from mechanism.core.progress import progress_bar

from . import cli


def main(argv=None):
    parser = cli.parser(__doc__, "results/gradients", "one case")
    parser.add_argument("--cases", type=int, default=10, help="random cases")
    args = parser.parse_args(argv)
    mech.enable_compilation_cache()   # on by default in experiments (HEXAFLEX_CACHE_DIR)
    n = 1 if args.quick else args.cases
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    worst = {}
    t0 = time.perf_counter()
    for i, case in enumerate(progress_bar(cases(n, args.seed), not args.no_progress,
                                          total=n, desc="gradient cases")):
        reports = {"mechanism": check_mechanism(case), "workspace": check_workspace(case[0])}
        for report in reports.values():
            for key, check in report.items():
                quantity, _, group = key.rpartition(":")
                entry = worst.setdefault(quantity or "workspace_volume", {}).setdefault(group, check)
                if check.error >= entry.error:
                    worst[quantity or "workspace_volume"][group] = check
        print(f"case {i + 1}/{n} ({time.perf_counter() - t0:.0f} s): worst "
              + ", ".join(f"{q} {max(c.error for c in g.values()):.1e}" for q, g in worst.items()))
    summary = {q: {g: c._asdict() for g, c in groups.items()} for q, groups in worst.items()}
    result = {"cases": n, "bar": BAR, "floor": FLOOR, "tol_N": TOL.tol, "worst": summary,
              "passed": all(c.error <= BAR for g in worst.values() for c in g.values())}
    (out / "report.json").write_text(json.dumps(result, indent=1))
    for q, groups in worst.items():
        name, check = max(groups.items(), key=lambda kv: kv[1].error)
        print(f"{q:18s} worst {check.error:.1e} ({name}, step {check.step:g}, order "
              f"{check.order})")
    print(f"wrote {out / 'report.json'}; all within {BAR:g}: {result['passed']}")
    cli.summary_table(f"Summary: implicit derivatives against central differences ({n} cases)",
                      [(q, max(c.error for c in g.values()),
                        max(g.items(), key=lambda kv: kv[1].error)[0]) for q, g in worst.items()]
                      + [("all within", BAR, "passed" if result["passed"] else "FAILED")],
                      header=("quantity", "worst relative error", "group"))
    return result


if __name__ == "__main__":
    sys.exit(0 if main()["passed"] else 1)
