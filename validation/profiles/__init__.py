"""Named sweep profiles: ``validation/profiles/<name>.toml``, in the sweep file format of
:mod:`validation.sweep`. ``fastslam-bench sweep --profile NAME`` runs one."""

from __future__ import annotations

from pathlib import Path

from datasets.errors import ConfigError

PROFILE_DIR = Path(__file__).resolve().parent


def list_profiles() -> list[str]:
    return sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))


def profile_path(name: str) -> Path:
    """The file of profile ``name`` (ConfigError naming the known profiles if there is none)."""
    p = PROFILE_DIR / f"{name}.toml"
    if "/" in name or "\\" in name or not p.is_file():
        raise ConfigError(f"unknown profile {name!r} (known: {', '.join(list_profiles()) or 'none'})",
                          field="--profile")
    return p


def load_profile(name: str, course: str | None = None, data: str | None = None):
    """The resolved :class:`validation.sweep.SweepConfig` of profile ``name``."""
    from validation.sweep import load_sweep

    return load_sweep(profile_path(name), course=course, data=data)
