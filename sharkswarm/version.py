"""The code version a run records next to its results."""

from __future__ import annotations

import subprocess
from pathlib import Path

from . import __version__


def code_version() -> str:
    """`git describe --always --dirty --tags` of the source checkout, or the package version if not in one."""
    try:
        described = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], capture_output=True,
                                   text=True, cwd=Path(__file__).resolve().parent, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        described = ""
    return described or f"sharkswarm {__version__}"
