"""A real small filesystem for disk-full tests: a tmpfs mounted for the test, always unmounted."""

from __future__ import annotations

import contextlib
import subprocess
from pathlib import Path

import pytest


@contextlib.contextmanager
def small_tmpfs(directory: Path, size: str):
    """Mount a tmpfs of ``size`` (e.g. ``"1m"``) on ``directory``; skips where mounting is not permitted."""
    directory.mkdir(parents=True, exist_ok=True)
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(directory)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here (needs root / CAP_SYS_ADMIN): {mounted.stderr.strip()}")
    try:
        yield directory
    finally:
        subprocess.run(["umount", "-l", str(directory)], check=False)


def grow_tmpfs(directory: Path, size: str) -> None:
    """Give the mounted tmpfs more room (the operator freed space)."""
    subprocess.run(["mount", "-o", f"remount,size={size}", str(directory)], check=True)
