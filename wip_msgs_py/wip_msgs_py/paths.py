"""Locate the project's ``config/`` directory (robot descriptions and YAML parameters).

Resolution order:

1. ``$WIP_CONFIG_DIR`` if set;
2. ``<share>/wip_msgs_py/config`` of an installed package (colcon install or pip install);
3. the ``config/`` directory of the source checkout this module lives in (editable installs).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path


class ConfigNotFoundError(FileNotFoundError):
    """Raised when no config directory, or no file inside it, can be found."""


def _candidates() -> list[Path]:
    found: list[Path] = []
    env = os.environ.get("WIP_CONFIG_DIR")
    if env:
        found.append(Path(env))
    for prefix in (*os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep), sys.prefix):
        if prefix:
            found.append(Path(prefix) / "share" / "wip_msgs_py" / "config")
    found.append(Path(__file__).resolve().parents[2] / "config")
    return found


def config_dir() -> Path:
    """Return the first existing config directory."""
    for candidate in _candidates():
        if (candidate / "robots").is_dir():
            return candidate
    raise ConfigNotFoundError(
        "no config directory found; set WIP_CONFIG_DIR or install wip_msgs_py "
        f"(looked in: {', '.join(str(c) for c in _candidates())})"
    )


def config_path(*parts: str) -> Path:
    """Return ``config_dir()/parts...``, raising :class:`ConfigNotFoundError` if it is missing."""
    path = config_dir().joinpath(*parts)
    if not path.exists():
        raise ConfigNotFoundError(f"config file not found: {path}")
    return path
