"""Architecture rules, checked on the source (stdlib ``ast``; cycle detection by ``graphlib``):

- no project file reads another project module's ``_private`` name (``from m import _x``, ``m._x``,
  ``import m._x``); the packages, tests/ and bench/ are scanned;
- no import cycle among the packages' modules (module-level and function-local imports alike,
  except under ``if TYPE_CHECKING:``);
- every numba kernel is compiled under the one cache policy (``pzdrig.numba_cache.cached_njit``);
- no tracked .py file of the packages, tests/ or bench/ has more than 400 lines (issue 11).

The rules are checked per area (a top-level folder; rig/sim/ and each tests/ folder on their own), so a
failure names the area that broke it.
"""

from __future__ import annotations

import ast
import graphlib
import importlib
import re
import shutil
import subprocess
import textwrap
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("pzdrig", "rig", "service", "identify", "control")
HELPER_FOLDERS = ("tests", "bench")


@dataclass(frozen=True)
class Module:
    name: str  # dotted, e.g. "pzdrig.rig.sim.damper"; a package's __init__ is the package's name
    path: Path
    is_package: bool


AREAS = ("rig", "service", "identify", "control")
"""The folders installed under the ``pzdrig`` namespace (``rig/`` is ``pzdrig.rig``)."""


def area_of(module: str) -> str:
    """'rig.sim' for rig/sim/, 'tests.<x>' for tests/<x>/, else the top-level folder."""
    parts = module.split(".")
    if parts[0] == "pzdrig" and len(parts) > 1 and parts[1] in AREAS:
        parts = parts[1:]
    return ".".join(parts[:2]) if parts[0] in ("rig", "tests") and len(parts) > 2 else parts[0]


def is_private(name: str) -> bool:
    return name.startswith("_") and not (name.startswith("__") and name.endswith("__"))


def _is_type_checking(test: ast.expr) -> bool:
    return (isinstance(test, ast.Name) and test.id == "TYPE_CHECKING") or (
        isinstance(test, ast.Attribute) and test.attr == "TYPE_CHECKING"
    )


def import_nodes(tree: ast.AST) -> list[ast.Import | ast.ImportFrom]:
    """Every import statement at any depth, except in the body of ``if TYPE_CHECKING:``."""
    found: list[ast.Import | ast.ImportFrom] = []

    def visit(node: ast.AST) -> None:
        if isinstance(node, ast.Import | ast.ImportFrom):
            found.append(node)
        children = node.orelse if isinstance(node, ast.If) and _is_type_checking(node.test) else (
            ast.iter_child_nodes(node))
        for child in children:
            visit(child)

    visit(tree)
    return found


class Project:
    """The modules under ``root``: its packages (the import graph) and helper folders (scanned too)."""

    def __init__(self, root: Path, packages=PACKAGES, helper_folders=HELPER_FOLDERS) -> None:
        self.root, self.packages, self.helper_folders = root, packages, helper_folders

    def _files(self, folder: str) -> list[Path]:
        return [p for p in sorted((self.root / folder).rglob("*.py")) if "__pycache__" not in p.parts]

    def _module(self, path: Path) -> Module:
        parts = list(path.relative_to(self.root).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        if parts[0] in AREAS:  # installed as pzdrig.<area> (pyproject's package-dir)
            parts.insert(0, "pzdrig")
        return Module(".".join(parts[:-1] if is_package else parts), path, is_package)

    @cached_property
    def modules(self) -> dict[str, Module]:
        """The packages' modules by dotted name."""
        return {m.name: m for f in self.packages for m in map(self._module, self._files(f))}

    @cached_property
    def helpers(self) -> dict[str, Module]:
        """tests/ and bench/ modules by dotted name and by the bare name they are imported under
        when their folder is on sys.path (``from id_synth import ...``)."""
        found = [self._module(p) for f in self.helper_folders for p in self._files(f)]
        bare = {m.path.stem: m for m in found if m.path.stem not in ("conftest", "__init__")}
        return bare | {m.name: m for m in found}

    def scanned(self) -> list[Module]:
        return [*self.modules.values(), *(self._module(p) for f in self.helper_folders for p in self._files(f))]

    def tree(self, module: Module) -> ast.Module:
        return ast.parse(module.path.read_text(), filename=str(module.path))

    def _known(self, dotted: str, helpers: bool = True) -> bool:
        return dotted in self.modules or (helpers and dotted in self.helpers)

    def longest(self, dotted: str, helpers: bool = True) -> str | None:
        """The longest prefix of ``dotted`` that is a known module."""
        parts = dotted.split(".")
        prefixes = (".".join(parts[:n]) for n in range(len(parts), 0, -1))
        return next((p for p in prefixes if self._known(p, helpers)), None)

    @staticmethod
    def absolute(module: Module, node: ast.ImportFrom) -> str:
        """The absolute module name of a ``from ... import`` (relative levels resolved)."""
        if not node.level:
            return node.module or ""
        base = module.name.split(".")[: None if module.is_package else -1]
        base = base[: len(base) - (node.level - 1)]
        return ".".join(base + ([node.module] if node.module else []))

    def imports_of(self, module: Module) -> set[str]:
        """The packages' modules ``module`` imports (for ``from m import x``: m.x if a module, else m)."""
        out = set()
        for node in import_nodes(self.tree(module)):
            if isinstance(node, ast.Import):
                targets = [self.longest(a.name, helpers=False) for a in node.names]
            else:
                source = self.absolute(module, node)
                targets = [self.longest(f"{source}.{a.name}", False) or self.longest(source, False)
                           for a in node.names]
            out |= {t for t in targets if t is not None and t != module.name}
        return out

    def cycles(self) -> list[list[str]]:
        """Import cycles [a, b, ..., a] (each module imports the next): one per ``graphlib.CycleError``,
        each broken at its first edge until the graph sorts."""
        graph = {name: self.imports_of(m) for name, m in self.modules.items()}
        found = []
        while True:
            try:
                graphlib.TopologicalSorter(graph).prepare()
                return found
            except graphlib.CycleError as e:
                cycle = list(reversed(e.args[1]))  # graphlib lists each node before the ones needing it
                found.append(cycle)
                graph[cycle[0]].discard(cycle[1])

    def private_hits(self, module: Module) -> list[str]:
        """'file:line: what' for every private name of another known module that ``module`` reads."""
        where = module.path.relative_to(self.root)
        hits: list[str] = []
        aliases: dict[str, str] = {}  # local name -> known module it is bound to
        tree = self.tree(module)
        for node in import_nodes(tree):
            if isinstance(node, ast.Import):
                for a in node.names:
                    if (target := self.longest(a.name)) is None:
                        continue
                    if any(map(is_private, a.name.split("."))):
                        hits.append(f"{where}:{node.lineno}: import {a.name}")
                    top = a.name.split(".")[0]
                    if a.asname:
                        aliases[a.asname] = target
                    elif self._known(top):
                        aliases[top] = top
                continue
            source = self.absolute(module, node)
            if self.longest(source) is None:
                continue
            for a in node.names:
                if is_private(a.name) or any(map(is_private, source.split("."))):
                    hits.append(f"{where}:{node.lineno}: from {source} import {a.name}")
                if self._known(f"{source}.{a.name}"):
                    aliases[a.asname or a.name] = f"{source}.{a.name}"
        for node in ast.walk(tree):
            if not isinstance(node, ast.Attribute):
                continue
            chain, base = [node.attr], node.value
            while isinstance(base, ast.Attribute):
                chain.insert(0, base.attr)
                base = base.value
            if not isinstance(base, ast.Name) or base.id not in aliases:
                continue
            dotted = aliases[base.id]
            for part in chain:
                if self._known(f"{dotted}.{part}"):
                    dotted = f"{dotted}.{part}"
                    continue
                if is_private(part) and dotted != module.name:
                    hits.append(f"{where}:{node.lineno}: {dotted}.{part}")
                break
        return sorted(set(hits))


PROJECT = Project(ROOT)


def _areas(modules) -> list[str]:
    return sorted({area_of(m.name) for m in modules})


@pytest.mark.parametrize("area", _areas(PROJECT.scanned()))
def test_no_private_name_read_across_modules(area):
    hits = [h for m in PROJECT.scanned() if area_of(m.name) == area for h in PROJECT.private_hits(m)]
    assert hits == [], "private names of other modules read:\n" + "\n".join(hits)


@pytest.mark.parametrize("area", _areas(PROJECT.modules.values()))
def test_no_import_cycle(area):
    cycles = [c for c in PROJECT.cycles() if any(area_of(m) == area for m in c)]
    assert cycles == [], "import cycles:\n" + "\n".join(" -> ".join(c) for c in cycles)


def _cached_jit_calls(tree: ast.AST) -> list[int]:
    """Lines of ``njit(...)``/``jit(...)`` (bare or ``numba.``) calls that pass ``cache=`` other than False."""
    lines = []
    for node in ast.walk(tree):
        if not isinstance(node, ast.Call):
            continue
        name = node.func.attr if isinstance(node.func, ast.Attribute) else getattr(node.func, "id", "")
        cache = [k.value for k in node.keywords if k.arg == "cache"]
        if name in ("jit", "njit") and cache and not (isinstance(cache[0], ast.Constant) and cache[0].value is False):
            lines.append(node.lineno)
    return lines


def test_every_cached_numba_kernel_is_under_the_cache_policy():
    """No ``njit(cache=...)`` outside pzdrig/numba_cache.py in any project file (AST), and every
    compiled function of the packages' kernel modules carries the policy's cache (imported here)."""
    from numba.core.dispatcher import Dispatcher

    from pzdrig.numba_cache import uses_policy

    raw = [f"{m.path.relative_to(ROOT)}:{line}" for m in PROJECT.scanned() if m.name != "pzdrig.numba_cache"
           for line in _cached_jit_calls(PROJECT.tree(m))]
    assert raw == [], "numba caching outside the policy:\n" + "\n".join(raw)
    kernel_modules = [m.name for m in PROJECT.modules.values() if "cached_njit" in m.path.read_text()]
    assert {"pzdrig.control.plate", "pzdrig.rig.sim.plant", "pzdrig.rig.sim.response", "pzdrig.identify.kernels"} <= set(kernel_modules)
    kernels = {f"{name}.{k}": v for name in kernel_modules for k, v in vars(importlib.import_module(name)).items()
               if isinstance(v, Dispatcher) and v.py_func.__module__ == name}
    assert len(kernels) >= 20
    assert sorted(k for k, v in kernels.items() if not uses_policy(v)) == []


# -- the checker itself, on a small tree with known faults ----------------------------------------

def test_checker_finds_private_reads_and_cycles(tmp_path):
    files = {
        "pkg/__init__.py": "",
        "pkg/a.py": """
            from typing import TYPE_CHECKING
            from pkg.b import _hidden, shown
            import pkg.b
            import pkg.b as bee
            if TYPE_CHECKING:
                from pkg.c import C
            def f():
                return pkg.b._other + bee._third + bee.shown + shown
            """,
        "pkg/b.py": "def g():\n    from . import a\n    return a.__name__\n",
        "pkg/c.py": "from pkg.a import f\n",
        "pkg/d.py": "from .b import shown\nfrom pkg import b\nx = b._fourth\n",
        "tests/test_x.py": "from helper import _tool\nimport pkg.c\n",
        "tests/helper.py": "_tool = 1\n",
    }
    for rel, text in files.items():
        (tmp_path / rel).parent.mkdir(parents=True, exist_ok=True)
        (tmp_path / rel).write_text(textwrap.dedent(text))
    project = Project(tmp_path, packages=("pkg",), helper_folders=("tests",))
    hits = {m.name: project.private_hits(m) for m in project.scanned()}
    assert hits["pkg.a"] == ["pkg/a.py:3: from pkg.b import _hidden", "pkg/a.py:9: pkg.b._other",
                             "pkg/a.py:9: pkg.b._third"]
    assert hits["pkg.d"] == ["pkg/d.py:3: pkg.b._fourth"]
    assert hits["tests.test_x"] == ["tests/test_x.py:1: from helper import _tool"]
    assert hits["pkg.b"] == hits["pkg.c"] == []
    # a <-> b through b's function-local import; a -> c only under TYPE_CHECKING, so no a -> c -> a
    assert project.imports_of(project.modules["pkg.a"]) == {"pkg.b"}
    assert project.cycles() in (
        [["pkg.a", "pkg.b", "pkg.a"]], [["pkg.b", "pkg.a", "pkg.b"]])


# -- SQL lives in service/storage/ only ------------------------------------------------------------

SQL_STATEMENT = re.compile(
    r"\bSELECT\b[\s\S]+?\bFROM\b|\bINSERT\s+(?:OR\s+\w+\s+)?INTO\b|\bUPDATE\s+\w+\s+SET\b|\bDELETE\s+FROM\b"
    r"|\b(?:CREATE|ALTER|DROP)\s+(?:TABLE|INDEX|VIEW)\b|\bPRAGMA\s+\w+|\bBEGIN\s+(?:IMMEDIATE|EXCLUSIVE)\b",
    re.IGNORECASE)


def sql_strings(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, text) of every string constant (f-string parts included) that reads as an SQL statement."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.JoinedStr):  # f"UPDATE {table} SET ...": the constant parts around a placeholder
            text = "".join(v.value if isinstance(v, ast.Constant) else "x" for v in node.values)
        elif isinstance(node, ast.Constant) and isinstance(node.value, str):
            text = node.value
        else:
            continue
        if SQL_STATEMENT.search(text):
            found.append((node.lineno, text))
    return sorted(set(found))


def test_no_sql_outside_service_storage():
    """Every SQL statement of the service is in service/storage/ (AST scan of its string constants)."""
    hits = [f"{m.path.relative_to(ROOT)}:{line}: {text[:60]!r}" for m in PROJECT.modules.values()
            if m.name.startswith("pzdrig.service.") and not m.name.startswith("pzdrig.service.storage")
            for line, text in sql_strings(PROJECT.tree(m))]
    assert hits == [], "SQL outside service/storage/:\n" + "\n".join(hits)


def test_sql_checker_finds_statements_in_strings_and_f_strings():
    tree = ast.parse(textwrap.dedent('''
        """Docstring: select the steps to show."""
        a = "SELECT id FROM runs"
        b = f"UPDATE {table} SET state = ?"
        c = ("insert into dampers (id) "
             "VALUES (?)")
        d = "delete from audit"
        e = "PRAGMA journal_mode"
        f = "an update of the set, a selection"
        g = "INSERT OR REPLACE INTO steps"
        '''))
    assert [line for line, _ in sql_strings(tree)] == [3, 4, 5, 7, 8, 10]


# -- no module over 400 lines (issue 11) -----------------------------------------------------------

MAX_MODULE_LINES = 400


def tracked_py_files(root: Path, folders=(*PACKAGES, *HELPER_FOLDERS)) -> list[Path]:
    """The .py files git tracks under ``folders`` of ``root`` that exist in the working tree; every .py
    file under them when ``root`` is not a git checkout (or git is absent)."""
    try:
        listed = subprocess.run(["git", "-C", str(root), "ls-files", "-z", "--", *folders], capture_output=True,
                                text=True, check=True, timeout=60).stdout.split("\0")
    except (OSError, subprocess.CalledProcessError):
        listed = [str(p.relative_to(root)) for f in folders for p in (root / f).rglob("*.py")]
    return sorted(root / rel for rel in listed if rel.endswith(".py") and (root / rel).is_file())


def long_modules(root: Path, paths: list[Path], limit: int = MAX_MODULE_LINES) -> list[str]:
    """'path: N lines' for every file of ``paths`` with more than ``limit`` lines."""
    counts = ((p, len(p.read_text().splitlines())) for p in paths)
    return [f"{p.relative_to(root)}: {n} lines" for p, n in counts if n > limit]


def test_no_module_over_400_lines():
    files = tracked_py_files(ROOT)
    assert any(p.name == "test_architecture.py" for p in files), "the file list is empty or wrong"
    long = long_modules(ROOT, files)
    assert long == [], f"modules over {MAX_MODULE_LINES} lines:\n" + "\n".join(long)


def test_line_checker_lists_the_long_tracked_files(tmp_path):
    """On a small git checkout: a tracked file over the limit is listed with its count, one at the limit
    and an untracked or a non-.py one are not; without git metadata every .py file counts."""
    (tmp_path / "pkg").mkdir()
    files = {"pkg/long.py": 401, "pkg/ok.py": 400, "pkg/notes.txt": 900, "pkg/untracked.py": 500}
    for rel, lines in files.items():
        (tmp_path / rel).write_text("x = 1\n" * lines)
    git = ["git", "-C", str(tmp_path), "-c", "user.name=t", "-c", "user.email=t@t"]
    subprocess.run([*git, "init", "-q"], check=True)
    subprocess.run([*git, "add", "pkg/long.py", "pkg/ok.py", "pkg/notes.txt"], check=True)
    tracked = tracked_py_files(tmp_path, ("pkg",))
    assert [p.name for p in tracked] == ["long.py", "ok.py"]
    assert long_modules(tmp_path, tracked) == ["pkg/long.py: 401 lines"]
    shutil.rmtree(tmp_path / ".git")
    assert long_modules(tmp_path, tracked_py_files(tmp_path, ("pkg",))) == [
        "pkg/long.py: 401 lines", "pkg/untracked.py: 500 lines"]

