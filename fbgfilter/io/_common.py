"""What the file readers share: the error types, plausible ranges and message helpers."""

from __future__ import annotations

import tomllib
from os import PathLike
from typing import Any, Sequence

__all__ = ["FileFormatError", "ConfigError", "CURVATURE_LIMIT", "WAVELENGTH_RANGE_NM",
           "read_text", "read_toml"]

#: |curvature| in a recording or configuration at or beyond which a file is refused as a
#: unit mistake, 1/m (bend radius 0.1 mm; the rod-free limit). With a known rod the
#: tighter elastic range of the rod (``Rod.max_curvature``, a surface strain of
#: ``Rod.strain_limit``) applies to recordings: such frames are kept and the estimators
#: reject them
CURVATURE_LIMIT = 1e4
#: plausible Bragg wavelengths, nm (silica-fiber interrogators work within this band)
WAVELENGTH_RANGE_NM = (800.0, 1700.0)


class FileFormatError(ValueError):
    """A file that cannot be read as the expected fbgfilter format (one-line message)."""


class ConfigError(FileFormatError):
    """An invalid configuration: unknown, missing or mistyped key, or implausible value."""


def read_text(path: str | PathLike, error: type = FileFormatError) -> str:
    """The UTF-8 text of a file (a byte-order mark dropped); ``error`` (a
    FileFormatError) naming the file when it is not UTF-8. OSError when unreadable."""
    with open(path, "rb") as fh:
        raw = fh.read()
    try:
        return raw.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise error(f"{path}: not a UTF-8 text file ({err.reason})") from None


def read_toml(path: str | PathLike) -> dict[str, Any]:
    """The TOML document of a file; ConfigError naming the file when it is not UTF-8
    text or not valid TOML."""
    try:
        return tomllib.loads(read_text(path, ConfigError))
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{path}: not valid TOML: {err}") from None


def _fmt(x: float) -> str:
    """Short human-readable number (for messages)."""
    return f"{x:.6g}"


def _list(names: Sequence[str], limit: int = 8) -> str:
    names = [n or "(unnamed)" for n in names]
    if len(names) <= limit:
        return ", ".join(names)
    return ", ".join(names[:limit]) + f", ... ({len(names)} in all)"
