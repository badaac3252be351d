"""The code version a run records next to its results."""

from __future__ import annotations

import subprocess
from pathlib import Path

from . import __version__

CHECKOUT = Path(__file__).resolve().parents[1]  # the source checkout's root, when imported from one


def code_version() -> str:
    """`git describe --always --dirty --tags` of the source checkout (an editable install), else the package
    version: an installed wheel never runs git, even from a virtual environment inside some repository."""
    if not (CHECKOUT / "pyproject.toml").is_file():
        return f"sharkswarm {__version__}"
    try:
        described = subprocess.run(["git", "describe", "--always", "--dirty", "--tags"], capture_output=True,
                                   text=True, cwd=CHECKOUT, timeout=10).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        described = ""
    return described or f"sharkswarm {__version__}"
