"""One namespace: rig/, service/, identify/ and control/ install as pzdrig.rig, pzdrig.service, ... (issue 11).

``import rig`` or ``from service.x import y`` would import a second copy of a module, or a user's own
``control.py``; a package folder missing from pyproject's list would be missing from the wheel.
"""

from __future__ import annotations

import ast
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
AREAS = ("rig", "service", "identify", "control")
SCANNED = ("pzdrig", *AREAS, "tests", "bench")


def test_no_module_imports_an_area_by_its_bare_top_level_name():
    hits = []
    for path in (p for folder in SCANNED for p in sorted((ROOT / folder).rglob("*.py"))):
        for node in ast.walk(ast.parse(path.read_text(), str(path))):
            if isinstance(node, ast.Import):
                names = [alias.name for alias in node.names]
            elif isinstance(node, ast.ImportFrom) and node.module and not node.level:
                names = [node.module]
            else:
                continue
            hits += [f"{path.relative_to(ROOT)}:{node.lineno}: {name}" for name in names
                     if name.split(".")[0] in AREAS]
    assert hits == [], "bare area imports (use pzdrig.<area>):\n" + "\n".join(hits)


def test_pyproject_installs_every_package_folder_under_the_namespace():
    setuptools = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert setuptools["package-dir"] == {"pzdrig": "pzdrig", **{f"pzdrig.{a}": a for a in AREAS}}
    folders = {"pzdrig"} | {"pzdrig." + ".".join(init.parent.relative_to(ROOT).parts)
                            for area in AREAS for init in (ROOT / area).rglob("__init__.py")}
    assert set(setuptools["packages"]) == folders


def test_the_areas_import_only_under_the_namespace(tmp_path):
    """From a folder that is not the source tree, ``pzdrig.rig`` imports and a bare ``rig`` does not."""
    import subprocess
    import sys

    done = subprocess.run([sys.executable, "-c", "import pzdrig.rig.rig, pzdrig.service.api.app\n"
                           "import importlib.util as u\nprint([u.find_spec(a) is None for a in "
                           + repr(AREAS) + "])"], cwd=tmp_path, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == str([True] * len(AREAS))
