"""The sources of an identification job over the API (``service.sources``) as 422s naming
``sources[i]``, and the roots under which job errors show server paths relative."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi.exceptions import RequestValidationError
from pzdrig.service.sources import SourceError, public_text, resolve_sources


def public_roots(service: Any) -> list[tuple[Path, str, str]]:
    """(root, prefix, name): data dir paths become relative to it, and paths in an import dir outside
    the data dir ``<import dir>/...``."""
    data, folder = Path(service.data_dir), service.settings.import_path
    roots = [(data, "", "data dir")]
    if not folder.resolve().is_relative_to(data.resolve()):
        roots.append((folder, "<import dir>/", "import dir"))
    return roots


def import_label(service: Any) -> str:
    """The import folder as messages name it: relative to the data dir, never absolute."""
    data, folder = Path(service.data_dir).resolve(), service.settings.import_path.resolve()
    if folder.is_relative_to(data):
        return f"the import folder ({folder.relative_to(data)}/ in the data directory)"
    return "the import folder (Settings.import_dir)"


def public_error(service: Any, text: str) -> str:
    """``text`` with server paths relative to the data / import dir and no other absolute path."""
    return public_text(text, public_roots(service))


def source_paths(service: Any, sources: list[str], field: str = "sources") -> list[Path]:
    """The real paths of the sources, or a 422 naming ``sources[i]`` and what is allowed."""
    try:
        return resolve_sources(sources, service.settings.runs_dir, service.settings.import_path, import_label(service))
    except SourceError as exc:
        raise RequestValidationError([{"loc": ("body", field, exc.index), "msg": exc.message, "type": "value_error",
                                       "input": sources[exc.index]}]) from None
