"""Reading typed keys of a parsed TOML table: each bad key is a one-line ConfigError naming the file
and the key (``prefix`` + key, e.g. ``source.start`` or ``regimes[2].name``)."""

from __future__ import annotations

import re
from pathlib import Path

from datasets.errors import ConfigError, require_positive

#: a name that is also a safe file name (sweep, regime and label names)
SAFE_NAME = re.compile(r"^[A-Za-z0-9_.+=-]+$")


def err(msg: str, path, fld) -> ConfigError:
    return ConfigError(msg, path=path, field=fld)


def check_keys(d: dict, allowed, path, prefix: str = "") -> None:
    for key in d:
        if key not in allowed:
            raise err(f"unknown key {key!r} (known: {', '.join(allowed)})", path, f"{prefix}{key}")


def integer(d: dict, key: str, path, prefix: str = "", default=None, minimum=None) -> int:
    v = d.get(key, default)
    if isinstance(v, bool) or not isinstance(v, int):
        raise err(f"must be an integer, got {v!r}", path, prefix + key)
    if minimum is not None and v < minimum:
        raise err(f"must be >= {minimum}, got {v}", path, prefix + key)
    return v


def positive(d: dict, key: str, path, prefix: str = "", default=None) -> float:
    return require_positive(d.get(key, default), prefix + key, path=path)


def string(d: dict, key: str, path, prefix: str = "", default=None) -> str:
    v = d.get(key, default)
    if not isinstance(v, str) or not v:
        raise err(f"must be a non-empty string, got {v!r}", path, prefix + key)
    return v


def find_path(spec: str, base: Path | None) -> str:
    """A file path: as given if it exists (relative to the working directory), else beside the sweep file."""
    p = Path(spec).expanduser()
    if p.exists() or p.is_absolute() or base is None:
        return str(p.resolve()) if p.exists() else str(p)
    q = base / p
    return str(q.resolve()) if q.exists() else str(p)
