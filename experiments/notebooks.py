"""Executes every notebook in notebooks/ top to bottom and exports each to HTML.

Run `python -m experiments.notebooks [--quick] [--out results/notebooks] [--only NAME ...]
[--jobs N]` (needs the "notebooks" extra). --quick sets HEXAFLEX_QUICK=1 in the kernels (the
notebooks' small sizes, as in CI). Each notebook runs in its own kernel, N at a time (default one
per CPU core, at most 4: a kernel mostly compiles, on one core), the slowest of the last run's
(summary.json in --out) first, else the last notebook first (the later ones are the heavier),
its working directory --out. The executed copy (.ipynb, with outputs) and its HTML export go to
--out, and so do the figures (PNG) it displayed, as <notebook>_<n>.png, and summary.json (times).
The notebooks in git stay without outputs (tests/test_documentation.py). Exits with status 1
where a notebook fails.
"""

import base64
import concurrent.futures
import json
import multiprocessing
import os
import pathlib
import sys
import time

from mechanism.core.progress import progress_bar

from . import cli


NOTEBOOKS = pathlib.Path(__file__).resolve().parent.parent / "notebooks"


def run_notebook(path: pathlib.Path, out: pathlib.Path, quick: bool, timeout_s: int = 900):
    """Executes one notebook; writes the executed copy, its HTML and its PNG figures to `out`.

    Returns:
        {"notebook", "seconds", "ok", "error", "figures"}.
    """
    import nbformat
    from nbclient import NotebookClient
    from nbclient.exceptions import CellExecutionError
    from nbconvert import HTMLExporter

    nb = nbformat.read(path, as_version=4)
    env = dict(os.environ)
    if quick:
        env["HEXAFLEX_QUICK"] = "1"
    # the kernel starts in `out`, not beside the notebook: a notebook that reads a file by a path
    # relative to its own folder fails here, as it would for a user who runs it from elsewhere
    client = NotebookClient(nb, timeout=timeout_s, kernel_name="python3",
                            resources={"metadata": {"path": str(out.resolve())}})
    t0 = time.perf_counter()
    error = None
    saved = os.environ.copy()
    os.environ.update(env)          # the kernel inherits this process's environment
    try:
        client.execute()
    except CellExecutionError as e:
        error = f"{e.ename}: {e.evalue}"
    finally:
        os.environ.clear()
        os.environ.update(saved)
    seconds = time.perf_counter() - t0
    nbformat.write(nb, out / path.name)
    html, _ = HTMLExporter().from_notebook_node(nb)
    (out / path.with_suffix(".html").name).write_text(html)
    figures = 0
    for cell in nb.cells:
        for output in cell.get("outputs", []):
            png = output.get("data", {}).get("image/png")
            if png:
                figures += 1
                (out / f"{path.stem}_{figures}.png").write_bytes(base64.b64decode(png))
    return {"notebook": path.name, "seconds": seconds, "ok": error is None, "error": error,
            "figures": figures}


def _slowest_first(paths, summary):
    """The notebooks in the order to start them: by the last run's times (`summary`), longest
    first; the last notebook first where there is none."""
    try:
        seconds = {r["notebook"]: r["seconds"] for r in json.loads(summary.read_text())[
            "notebooks"]}
    except (OSError, ValueError, KeyError, TypeError):
        return list(reversed(paths))
    return sorted(paths, key=lambda p: -seconds.get(p.name, float("inf")))


def main(argv=None):
    parser = cli.parser(__doc__, "results/notebooks", "HEXAFLEX_QUICK=1: the notebooks' small "
                        "sizes (as in CI)")
    parser.add_argument("--only", nargs="+", default=None,
                        help="notebook names (stems) to run; default every one")
    parser.add_argument("--jobs", type=int, default=None,
                        help="notebooks run at once (default: one per CPU core, at most 4)")
    parser.add_argument("--max-total-s", type=float, default=None,
                        help="fail where all of them together take longer (s); CI: 600")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    paths = sorted(NOTEBOOKS.glob("*.ipynb"))
    if args.only:
        paths = [p for p in paths if p.stem in args.only]
    if not paths:
        print("no notebooks to run", file=sys.stderr)
        return 1
    jobs = args.jobs or min(4, os.cpu_count() or 1)
    if jobs < 1:
        parser.error(f"--jobs must be at least 1, got {jobs}")
    rows = {}
    t0 = time.perf_counter()
    # fresh worker processes (spawn): this one has imported JAX, whose threads a fork would copy
    with concurrent.futures.ProcessPoolExecutor(max_workers=min(jobs, len(paths)),
                                                mp_context=multiprocessing.get_context("spawn")
                                                ) as pool:
        futures = {pool.submit(run_notebook, path, out, args.quick): path
                   for path in _slowest_first(paths, out / "summary.json")}
        for future in progress_bar(concurrent.futures.as_completed(futures), not args.no_progress,
                                   desc="notebooks", total=len(futures)):
            row = future.result()
            rows[row["notebook"]] = row
            print(f"{row['notebook']}: {'ok' if row['ok'] else 'FAILED: ' + row['error']} in "
                  f"{row['seconds']:.0f} s, {row['figures']} figures", flush=True)
    rows = [rows[p.name] for p in paths]
    total = time.perf_counter() - t0
    cli.summary_table(
        f"Summary: notebooks executed{' (HEXAFLEX_QUICK=1)' if args.quick else ''} in "
        f"{total:.0f} s, {jobs} at a time, written to {out}/",
        [(r["notebook"], "ok" if r["ok"] else "FAILED", f"{r['seconds']:.0f} s", r["figures"])
         for r in rows], header=("notebook", "status", "time", "figures"))
    (out / "summary.json").write_text(json.dumps({"quick": args.quick, "total_s": total,
                                                  "jobs": jobs, "notebooks": rows}, indent=1))
    slow = args.max_total_s is not None and total > args.max_total_s
    if slow:
        print(f"the notebooks took {total:.0f} s, over the {args.max_total_s:.0f} s allowed",
              file=sys.stderr)
    return 0 if all(r["ok"] for r in rows) and not slow else 1


if __name__ == "__main__":
    sys.exit(main())
