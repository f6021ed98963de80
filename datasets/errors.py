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


def require_positive(value, field: str, *, path=None, allow_zero: bool = False, allow_none: bool = False,
                     error: type[_LocatedError] = ConfigError):
    """``value`` as a float if it is a finite number > 0 (>= 0 with ``allow_zero``; None passes with
    ``allow_none``), else ``error`` naming the field (and file). Booleans are not numbers here."""
    import math

    if value is None and allow_none:
        return None
    ok = (not isinstance(value, bool) and isinstance(value, int | float)
          or type(value).__module__ == "numpy" and hasattr(value, "dtype") and value.dtype.kind in "iuf")
    ok = ok and math.isfinite(value) and (value > 0 or (allow_zero and value == 0))
    if not ok:
        kind = "non-negative" if allow_zero else "positive"
        raise error(f"must be a {kind} finite number, got {value!r}", path=path, field=field)
    return float(value)
