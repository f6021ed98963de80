"""Errors raised for bad input anywhere in the suite.

Every message names the file (when there is one), the field and the first bad record, so a user can
find the problem without a traceback. The command line turns any :class:`BenchError` into one line on
stderr and exit status 2.
"""

from __future__ import annotations


class BenchError(ValueError):
    """Base class of every user-facing input error of fastslam-bench."""


def _where(path, field, record) -> str:
    parts = []
    if path is not None:
        parts.append(str(path))
    if field is not None:
        parts.append(f"field {field!r}")
    if record is not None:
        parts.append(f"record {record}")
    return ": ".join([", ".join(parts)]) if parts else ""


class _LocatedError(BenchError):
    """An error that knows the file, field and record it is about."""

    kind = "input"

    def __init__(self, message: str, *, path=None, field=None, record=None):
        self.path = None if path is None else str(path)
        self.field = field
        self.record = record
        self.detail = message
        where = _where(path, field, record)
        super().__init__(f"{where}: {message}" if where else message)


class LogFormatError(_LocatedError):
    """A log file (or in-memory log) that breaks the log contract."""


class EstimateFormatError(_LocatedError):
    """An estimate file (or in-memory estimate) that breaks the estimate contract."""


class CourseFormatError(_LocatedError):
    """A course (landmark and waypoint map) that cannot be read or makes no sense."""


class DataFormatError(_LocatedError):
    """A real-data directory (e.g. UTIAS MRCLAM) that is missing files or has bad rows."""


class ConfigError(_LocatedError):
    """A configuration (sweep TOML, profile, command-line option) that is wrong."""


class DataFetchError(_LocatedError):
    """A dataset of the catalogue that is unknown, absent, cannot be downloaded or fails its hash check."""
