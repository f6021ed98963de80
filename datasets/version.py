"""The version of the installed suite, recorded in every file it writes (logs, estimates, sweeps)."""

from __future__ import annotations

from functools import lru_cache
from importlib import metadata


@lru_cache(maxsize=1)
def package_version() -> str:
    """``fastslam-bench``'s installed version, or "0+unknown" when run from a source tree."""
    try:
        return metadata.version("fastslam-bench")
    except metadata.PackageNotFoundError:
        return "0+unknown"
