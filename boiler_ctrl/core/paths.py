"""Where the project's installed data lives: a source checkout first, then an installed prefix."""

from __future__ import annotations

import os
import sys
from pathlib import Path

_CHECKOUT = Path(__file__).resolve().parents[2]  # boiler_ctrl/core/paths.py -> the checkout


def config_dir() -> Path:
    """``config/`` of the checkout, or ``<prefix>/share/boiler_ctrl/config`` when installed by colcon."""
    candidates = [_CHECKOUT / "config", Path(sys.prefix) / "share" / "boiler_ctrl" / "config"]
    candidates += [Path(p) / "share" / "boiler_ctrl" / "config" for p in _ament_prefixes()]
    return next((c for c in candidates if (c / "signals.yaml").is_file()), candidates[0])


def msg_defs_dirs() -> list[Path]:
    """Folders holding the ``msg/`` and ``srv/`` text of boiler_ctrl_msgs, best first."""
    candidates = [_CHECKOUT / "msg_defs", Path(sys.prefix) / "share" / "boiler_ctrl_msgs"]
    candidates += [Path(p) / "share" / "boiler_ctrl_msgs" for p in _ament_prefixes()]
    return [c for c in candidates if (c / "msg").is_dir()]


def _ament_prefixes() -> list[str]:
    return [p for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
