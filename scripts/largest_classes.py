"""The largest classes in the two programs, by source lines: the house's measure of a room grown too big.

    python scripts/largest_classes.py [--top N] [--limit LINES]

Prints a table (lines, methods, fields set in `__init__`, where) and exits 1 when a class passes
`--limit` (default 300), so a split that regrows is seen.
"""

from __future__ import annotations

import argparse
import ast
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
PACKAGES = ("offboard", "sitl_plant")


def _fields(cls: ast.ClassDef) -> int:
    """Attributes assigned on `self` in `__init__`, or annotated fields of a dataclass body."""
    names: set[str] = set()
    for node in cls.body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            names.add(node.target.id)
        if isinstance(node, ast.FunctionDef) and node.name == "__init__":
            for sub in ast.walk(node):
                targets = sub.targets if isinstance(sub, ast.Assign) else [getattr(sub, "target", None)]
                for t in targets:
                    if isinstance(t, ast.Attribute) and isinstance(t.value, ast.Name) and t.value.id == "self":
                        names.add(t.attr)
    return len(names)


def classes(root: Path = REPO) -> list[tuple[int, int, int, str]]:
    """(lines, methods, fields, 'path:Class') for every class in the two programs."""
    rows = []
    for package in PACKAGES:
        for path in sorted((root / package).rglob("*.py")):
            tree = ast.parse(path.read_text(), str(path))
            for node in ast.walk(tree):
                if isinstance(node, ast.ClassDef):
                    methods = sum(isinstance(n, (ast.FunctionDef, ast.AsyncFunctionDef)) for n in node.body)
                    lines = node.end_lineno - node.lineno + 1
                    rows.append((lines, methods, _fields(node), f"{path.relative_to(root)}:{node.name}"))
    return sorted(rows, reverse=True)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=10)
    ap.add_argument("--limit", type=int, default=300)
    args = ap.parse_args(argv)
    rows = classes()
    print("| lines | methods | fields | class |\n|---:|---:|---:|---|")
    for lines, methods, fields, where in rows[: args.top]:
        print(f"| {lines} | {methods} | {fields} | `{where}` |")
    over = [r for r in rows if r[0] > args.limit]
    return 1 if over else 0


if __name__ == "__main__":
    sys.exit(main())
