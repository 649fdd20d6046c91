"""Waiting for what a running graph has recorded: conditions, never a sleep standing in for progress."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from boiler_ctrl.core import topics
from boiler_ctrl.io.mcap_scan import scan_mcap

GENEROUS_S = 300.0  # a deadline for a busy machine (both cores taken by others), not a measure of speed


def decisions(run_dir: Path) -> list[Any]:
    """The decisions recorded so far (the recorder flushes every tick; a file in progress reads too)."""
    files = sorted(run_dir.glob("*.mcap")) if run_dir.is_dir() else []
    return [m for path in files for m in scan_mcap(path).messages if topics.relative(m.topic) == topics.DECISION]


def wait_for_decisions(run_dir: Path, count: int, deadline_s: float = GENEROUS_S) -> int:
    """Wait until ``count`` decisions are recorded (or the deadline passed); how many there are."""
    deadline = time.monotonic() + deadline_s
    found = len(decisions(run_dir))
    while found < count and time.monotonic() < deadline:
        time.sleep(0.25)
        found = len(decisions(run_dir))
    return found
