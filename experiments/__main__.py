"""`python -m experiments`: the experiments, one line each, and how to run them."""

import ast
import pathlib


def main():
    here = pathlib.Path(__file__).parent
    rows = []
    for path in sorted(here.glob("*.py")):
        if path.stem.startswith("_") or path.stem == "cli":
            continue
        doc = ast.get_docstring(ast.parse(path.read_text())) or ""
        rows.append((path.stem, doc.splitlines()[0] if doc else ""))
    width = max(len(name) for name, _ in rows)
    print("Experiments (run `python -m experiments.<name> [--quick] [--out DIR] [--seed N]`; "
          "--help for more; outputs in experiments/README.md):\n")
    for name, line in rows:
        print(f"  {name:<{width}}  {line}")


if __name__ == "__main__":
    main()
