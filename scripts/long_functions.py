"""List the functions of a source tree longer than a limit (lines from ``def`` to the end).

    .venv/bin/python scripts/long_functions.py [ROOT=fusion] [--max-lines 100]

Exits 1 when any function is longer, so it can guard the house rule in CI.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path


def long_functions(root: Path, max_lines: int) -> list[tuple[int, str]]:
    """``(lines, "path:line name")`` of every function longer than ``max_lines``, longest
    first (decorators excluded, the docstring included)."""
    found = []
    for path in sorted(root.rglob("*.py")):
        tree = ast.parse(path.read_text(encoding="utf-8"), filename=str(path))
        for node in ast.walk(tree):
            if isinstance(node, ast.FunctionDef | ast.AsyncFunctionDef):
                lines = (node.end_lineno or node.lineno) - node.lineno + 1
                if lines > max_lines:
                    found.append((lines, f"{path}:{node.lineno} {node.name}"))
    return sorted(found, reverse=True)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default="fusion", type=Path)
    ap.add_argument("--max-lines", type=int, default=100)
    args = ap.parse_args()
    found = long_functions(args.root, args.max_lines)
    for lines, where in found:
        print(f"{lines:5d}  {where}")
    return 1 if found else 0


if __name__ == "__main__":
    sys.exit(main())
