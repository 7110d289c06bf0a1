"""The lean install (`pip install .`, what a companion computer needs) carries no test peer:
pyproject keeps MAVSDK, MAVProxy, pytest and hypothesis in the `test` extra, and every module
of the three packages imports, and both programs build their CLI, with those unimportable."""

from __future__ import annotations

import subprocess
import sys
import tomllib

from tests.conftest import REPO

TEST_ONLY = ("mavsdk", "MAVProxy", "pytest", "hypothesis")

PROBE = """
import importlib, importlib.abc, pkgutil, sys
BLOCKED = {blocked!r}
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"test-only package {{name}} imported by the runtime")
for name in list(sys.modules):
    if name.split(".")[0] in BLOCKED:
        del sys.modules[name]
sys.meta_path.insert(0, Block())
count = 0
for pkg in ("flightspec", "offboard", "sitl_plant"):
    root = importlib.import_module(pkg)
    for info in pkgutil.walk_packages(root.__path__, pkg + "."):
        importlib.import_module(info.name)
        count += 1
from offboard.cli import build_parser
from sitl_plant.cli import build_parser as plant
build_parser().format_help(); plant().format_help()
print("imported", count)
"""


def _requirement_names(reqs) -> set[str]:
    return {r.split(";")[0].split("[")[0].split("=")[0].split("<")[0].split(">")[0].strip().lower() for r in reqs}


def test_runtime_dependencies_hold_no_test_peer():
    project = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]
    runtime = _requirement_names(project["dependencies"])
    extra = _requirement_names(project["optional-dependencies"]["test"])
    assert not runtime & {n.lower() for n in TEST_ONLY}, runtime
    assert {n.lower() for n in TEST_ONLY} <= extra, extra


def test_every_module_imports_without_the_test_extra():
    out = subprocess.run(
        [sys.executable, "-c", PROBE.format(blocked=set(TEST_ONLY))],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    assert int(out.stdout.split()[-1]) > 60  # the walk really went through the packages
