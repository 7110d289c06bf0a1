"""The house's shape, held: no room grown too big, the arrows between packages pointing one way,
the math free of I/O, and no reference to a tracker a reader of the repository does not have."""

from __future__ import annotations

import ast
import importlib.util
import re
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
spec = importlib.util.spec_from_file_location("largest_classes", REPO / "scripts" / "largest_classes.py")
largest_classes = importlib.util.module_from_spec(spec)
spec.loader.exec_module(largest_classes)

MAX_CLASS_LINES = 300
MATH = ("offboard/model", "offboard/controllers", "offboard/estimators", "offboard/frames.py")
IO_MODULES = {"socket", "selectors", "zenoh", "pymavlink", "logging", "subprocess", "threading"}
# the one exception: the compiled solver runs the C compiler once, at build time, never in a period
BUILD_STEP = {("offboard/controllers/solvers/codegen.py", "subprocess")}


def _imports(path: Path) -> set[str]:
    """Top-level module names imported anywhere in `path`."""
    names = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            names.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names.add(node.module)
    return names


def _py(*roots: str) -> list[Path]:
    out = []
    for root in roots:
        p = REPO / root
        out.extend([p] if p.suffix == ".py" else sorted(p.rglob("*.py")))
    return out


def test_no_class_in_the_two_programs_passes_the_limit():
    rows = largest_classes.classes(REPO)
    assert rows, "no classes found: the scan is broken"
    over = [f"{where}: {lines} lines" for lines, _, _, where in rows if lines > MAX_CLASS_LINES]
    assert not over, "split these (python scripts/largest_classes.py):\n" + "\n".join(over)


@pytest.mark.parametrize(
    "package, forbidden",
    [("offboard", {"sitl_plant"}), ("sitl_plant", {"offboard"}), ("flightspec", {"offboard", "sitl_plant"})],
)
def test_the_programs_meet_only_on_the_wire(package, forbidden):
    bad = [
        f"{path.relative_to(REPO)} imports {name}"
        for path in _py(package)
        for name in _imports(path)
        if name.split(".")[0] in forbidden
    ]
    assert not bad, "\n".join(bad)


def test_the_math_holds_no_io():
    bad = [
        f"{path.relative_to(REPO)} imports {name}"
        for path in _py(*MATH)
        for name in _imports(path)
        if name.split(".")[0] in IO_MODULES and (str(path.relative_to(REPO)), name) not in BUILD_STEP
    ]
    assert not bad, "\n".join(bad)


def test_the_controllers_do_not_reach_up_into_the_config_or_the_loop():
    bad = [
        f"{path.relative_to(REPO)} imports {name}"
        for path in _py("offboard/controllers", "offboard/estimators", "offboard/model")
        for name in _imports(path)
        if name in {"offboard.config", "offboard.loop"} or name.startswith(("offboard.flight", "offboard.commands"))
    ]
    assert not bad, "\n".join(bad)


ISSUE = re.compile(r"\b[Ii]ssues? ?#?\d+")


def test_no_tracker_references_in_code_config_or_docs():
    files = _py("offboard", "sitl_plant", "flightspec", "benchmarks", "scripts", "tests")
    files += sorted((REPO / "config").rglob("*.toml")) + sorted((REPO / "docs").rglob("*.md"))
    files.append(REPO / "README.md")
    here = Path(__file__).resolve()
    bad = [
        f"{path.relative_to(REPO)}:{n}: {line.strip()}"
        for path in files
        if path.resolve() != here
        for n, line in enumerate(path.read_text().splitlines(), 1)
        if ISSUE.search(line)
    ]
    assert not bad, "say what and why instead:\n" + "\n".join(bad)
