"""Named sweep profiles: ``validation/profiles/<name>.toml``, in the sweep file format of
:mod:`validation.sweep`. ``fastslam-bench sweep --profile NAME`` runs one."""

from __future__ import annotations

import tomllib
from pathlib import Path

PROFILE_DIR = Path(__file__).resolve().parent


def list_profiles() -> list[str]:
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))


def describe_profiles() -> list[tuple[str, str]]:
    """(name, description) of every profile, read from the files (cheap: no sweep machinery)."""
    out = []
    for name in list_profiles():
        try:
            desc = str(tomllib.loads((PROFILE_DIR / f"{name}.toml").read_text()).get("description", ""))
        except (OSError, tomllib.TOMLDecodeError):
            desc = "(unreadable)"
        out.append((name, desc))
    return out


def profile_path(name: str) -> Path:
    """The file of profile ``name`` (ConfigError naming the known profiles if there is none)."""
    from datasets.errors import ConfigError

    p = PROFILE_DIR / f"{name}.toml"
    if "/" in name or "\\" in name or not p.is_file():
        raise ConfigError(f"unknown profile {name!r} (known: {', '.join(list_profiles()) or 'none'})",
                          field="--profile")
    return p


def load_profile(name: str, course: str | None = None, data: str | None = None):
    """The resolved :class:`validation.sweep.SweepConfig` of profile ``name``."""
    from validation.sweep import load_sweep

    return load_sweep(profile_path(name), course=course, data=data)
