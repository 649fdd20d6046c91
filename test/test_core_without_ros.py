"""The pure core never imports rclpy: it must import with rclpy made unimportable."""

from __future__ import annotations

import pkgutil
import subprocess
import sys

import boiler_ctrl


def _core_modules() -> list[str]:
    return sorted(
        m.name
        for m in pkgutil.walk_packages(boiler_ctrl.__path__, prefix="boiler_ctrl.")
        if not m.name.startswith("boiler_ctrl.nodes")
    )


def test_core_imports_without_rclpy():
    modules = _core_modules()
    assert "boiler_ctrl.catalog" in modules
    script = (
        "import sys\n"
        "for blocked in ('rclpy', 'boiler_ctrl_msgs', 'std_msgs', 'sklearn'):\n"
        "    sys.modules[blocked] = None\n"
        f"for name in {modules!r}:\n"
        "    __import__(name)\n"
        "leaked = sorted(m for m, mod in sys.modules.items() if m.startswith('rclpy') and mod is not None)\n"
        "assert not leaked, leaked\n"
    )
    result = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
