"""What the file readers share: the error types, plausible ranges and message helpers."""

from __future__ import annotations

from typing import Sequence

__all__ = ["FileFormatError", "ConfigError", "CURVATURE_LIMIT", "WAVELENGTH_RANGE_NM"]

#: largest plausible |curvature| in a recording or configuration, 1/m (bend radius 0.1 mm)
CURVATURE_LIMIT = 1e4
#: plausible Bragg wavelengths, nm (silica-fiber interrogators work within this band)
WAVELENGTH_RANGE_NM = (800.0, 1700.0)


class FileFormatError(ValueError):
    """A file that cannot be read as the expected fbgfilter format (one-line message)."""


class ConfigError(FileFormatError):
    """An invalid configuration: unknown, missing or mistyped key, or implausible value."""


def _fmt(x: float) -> str:
    """Short human-readable number (for messages)."""
    return f"{x:.6g}"


def _list(names: Sequence[str], limit: int = 8) -> str:
    names = [n or "(unnamed)" for n in names]
    if len(names) <= limit:
        return ", ".join(names)
    return ", ".join(names[:limit]) + f", ... ({len(names)} in all)"
