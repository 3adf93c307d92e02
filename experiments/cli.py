"""The experiments' one command-line convention: `--out`, `--quick`, `--seed`, `--no-progress`
(tqdm bars on long loops: `mechanism.core.progress`) and a summary table at the end of every run."""

import argparse
import pathlib

import mechanism as mech


def parser(doc: str, out: str, quick: str) -> argparse.ArgumentParser:
    """An argument parser with the common options.

    Args:
        doc: The experiment's module docstring (its first line is the description).
        out: The default output folder.
        quick: What --quick makes smaller (its help).
    """
    p = argparse.ArgumentParser(description=doc.splitlines()[0],
                                formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--out", default=out, help="output folder")
    p.add_argument("--quick", action="store_true", help=quick)
    p.add_argument("--seed", type=int, default=0, help="seed of the random draws")
    p.add_argument("--no-progress", action="store_true", help="no tqdm progress bars")
    return p


def start(args) -> pathlib.Path:
    """What an experiment does first: JAX's persistent caches on
    (`mechanism.enable_compilation_cache`), the output folder `args.out` made; returns it."""
    mech.enable_compilation_cache()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    return out


def summary_table(title: str, rows, header=("quantity", "value")) -> str:
    """Prints and returns a plain-text table: `rows` are tuples of cells (str or numbers; floats
    shown with 4 significant digits)."""
    def cell(v):
        if isinstance(v, float):
            return f"{v:.4g}"
        return "-" if v is None else str(v)

    table = [tuple(cell(v) for v in header)] + [tuple(cell(v) for v in r) for r in rows]
    widths = [max(len(r[k]) for r in table if k < len(r)) for k in range(len(header))]
    line = "+".join("-" * (w + 2) for w in widths)
    out = [f"\n{title}", line]
    for i, r in enumerate(table):
        out.append("|".join(f" {c:<{widths[k]}} " for k, c in enumerate(r)))
        if i == 0:
            out.append(line)
    out.append(line)
    text = "\n".join(out)
    print(text)
    return text
