"""Which files an identification requested over the API may read, and error texts without server paths.

Over the API a source is a run id (a run directory under the runs folder), or a path relative to the
import folder (``Settings.import_dir``, default ``<data_dir>/import``): a manifest (``*.toml``), a
folder holding ``manifest.toml``, or a run directory. Paths are resolved, symbolic links included, and
refused when they leave their folder; so are the test files a manifest names and the files of an
imported run. Files uploaded with the request are checked the same way against their upload folder.
The CLI (``pzdrig identify``) does not come through here: it reads what the local user names.
"""

from __future__ import annotations

import re
import tomllib
from pathlib import Path, PurePosixPath, PureWindowsPath

RUN_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,99}$")
ALLOWED = ("a run id, a path relative to the import folder (a manifest .toml, a folder with manifest.toml "
           "or a run directory), or files uploaded with POST /api/v1/identifications/upload")


class SourceError(ValueError):
    """A refused source: ``index`` into the request's sources, ``message`` without server paths."""

    def __init__(self, index: int, message: str) -> None:
        self.index = index
        self.message = message
        super().__init__(f"sources[{index}]: {message}")


def inside(path: Path, root: Path) -> bool:
    """``path`` resolved (symbolic links followed) lies in ``root`` resolved."""
    return path.resolve().is_relative_to(root.resolve())


def resolve_sources(sources: list[str], runs_dir: Path, import_dir: Path, import_label: str = "the import folder"
                    ) -> list[Path]:
    """The real path of each source, or SourceError for the first refused one.

    ``import_label`` names the import folder in messages (e.g. ``import/``), never its absolute path.
    """
    return [_resolve_one(i, source, runs_dir, import_dir, import_label) for i, source in enumerate(sources)]


def _resolve_one(index: int, source: str, runs_dir: Path, import_dir: Path, label: str) -> Path:
    if not source.strip():
        raise SourceError(index, f"empty; give {ALLOWED}")
    if "\x00" in source:
        raise SourceError(index, f"contains a NUL byte; give {ALLOWED}")
    if source.startswith(("/", "\\", "~")) or PureWindowsPath(source).drive:
        raise SourceError(index, f"absolute paths are not accepted over the API; give {ALLOWED}")
    if RUN_ID.match(source) and (runs_dir / source / "run.json").is_file() and inside(runs_dir / source, runs_dir):
        return (runs_dir / source).resolve()
    if ".." in PurePosixPath(source.replace("\\", "/")).parts:
        raise SourceError(index, f"'..' leaves {label}; give {ALLOWED}")
    candidate = import_dir / source
    if not inside(candidate, import_dir):
        raise SourceError(index, f"'{source}' resolves outside {label} (a symbolic link out of it?); give {ALLOWED}")
    path = candidate.resolve()
    if path.is_file() and path.suffix == ".toml":
        check_manifest_files(index, path, import_dir, label)
    elif path.is_dir() and (path / "run.json").is_file():
        check_run_files(index, path, import_dir, label)
    elif path.is_dir() and (path / "manifest.toml").is_file():
        check_manifest_files(index, path / "manifest.toml", import_dir, label)
    elif path.exists():
        raise SourceError(index, f"'{source}' in {label} is not a manifest (.toml), a folder with manifest.toml "
                                 f"or a run directory (with run.json)")
    else:
        raise SourceError(index, f"'{source}' is neither a run id (no such run) nor a file or folder in {label}; "
                                 f"give {ALLOWED}")
    return path


def check_manifest_files(index: int, manifest: Path, root: Path, label: str) -> None:
    """Every ``[[tests]]`` file of ``manifest`` is relative and lies in ``root``; the TOML parses."""
    try:
        document = tomllib.loads(manifest.read_text(errors="replace"))
    except tomllib.TOMLDecodeError as exc:
        raise SourceError(index, f"manifest '{manifest.name}' is not valid TOML: {exc}") from None
    tests = document.get("tests", [])
    for number, test in enumerate(tests if isinstance(tests, list) else []):
        file = test.get("file") if isinstance(test, dict) else None
        if not isinstance(file, str):
            continue  # the identify area reports the malformed entry
        where = f"manifest '{manifest.name}', [[tests]] entry {number}, file '{file}'"
        if "\x00" in file or file.startswith(("/", "\\", "~")) or PureWindowsPath(file).drive:
            raise SourceError(index, f"{where}: absolute paths are not accepted; give it relative to the manifest")
        if not inside(manifest.parent / file, root):
            raise SourceError(index, f"{where}: resolves outside {label}")


def check_run_files(index: int, run: Path, root: Path, label: str) -> None:
    """``run.json`` and every file under ``samples/`` of an imported run lie in ``root``."""
    for path in [run / "run.json", *sorted((run / "samples").glob("*"))]:
        if not inside(path, root):
            raise SourceError(index, f"run file '{path.relative_to(run)}' resolves outside {label}")


ABSOLUTE_PATH = re.compile(r"(?<![\w.~>-])/[^\s'\"(),;:]+")
PATH_CHAR = r"[^\s'\"(),;:]"


def public_text(text: str, roots: list[tuple[Path, str, str]]) -> str:
    """``text`` with no absolute server path: under a root ``(root, prefix, name)`` a path becomes
    ``prefix`` + its part relative to the root and the root itself ``<name>`` (longest root first);
    any other absolute path becomes ``<server path>``."""
    spelled = {(str(spelling), prefix, name) for root, prefix, name in roots
               for spelling in (root.absolute(), root.resolve())}
    for root, prefix, name in sorted(spelled, key=lambda entry: -len(entry[0])):
        text = re.sub(re.escape(root) + "/(?=" + PATH_CHAR + ")", lambda _m, p=prefix: p, text)
        text = re.sub(re.escape(root) + "(?!" + PATH_CHAR + ")", lambda _m, n=name: f"<{n}>", text)
    return ABSOLUTE_PATH.sub("<server path>", text)
