"""What the scan formats share: their libraries come with the `scans` extra, imported on first use."""

from __future__ import annotations

import importlib
from types import ModuleType

from services.core.errors import FailedPrecondition

EXTRA = "scans"


def scan_library(module: str, fmt: str) -> ModuleType:
    """The module, or a refusal that says which extra installs it (the service, not the file, lacks it)."""
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise missing(module, fmt) from exc


def missing(package: str, fmt: str) -> FailedPrecondition:
    return FailedPrecondition(
        f"reading {fmt} needs {package}, which this installation lacks: "
        f"install the {EXTRA} extra (pip install 'cloudsketch[{EXTRA}]')"
    )


def first_line(exc: BaseException) -> str:
    """A C++ library's exception text up to its debug dump (libE57Format appends file names and lines)."""
    text = str(exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
