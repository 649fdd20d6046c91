"""``boiler-ctrl bench audit``: record a closed-loop run of D plant days, then time its audit
(target: a 65-day recording, 13,000 ticks, audited in under 30 s)."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from boiler_ctrl.bench import machine_info, write_results

TARGET_S = 30.0


def run(models: Path, out: Path, days: float = 65.0) -> dict[str, Any]:
    from boiler_ctrl.audit import audit_run
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    with tempfile.TemporaryDirectory() as scratch:
        run_dir = Path(scratch) / "run"
        recorded = run_in_process(
            RunOptions(source="sim", models=models, days=days, seed=65, record=run_dir, mode="ON")
        )
        size_mb = sum(p.stat().st_size for p in run_dir.iterdir()) / 2**20
        start = time.perf_counter()
        report = audit_run(run_dir)
        seconds = time.perf_counter() - start
    results = {
        "days": days,
        "ticks": report.ticks,
        "recording_mb": size_mb,
        "record_wall_s": recorded.wall_s,
        "audit_s": seconds,
        "verdict": report.verdict,
        "target_s": TARGET_S,
        "meets_target": seconds < TARGET_S and report.verdict != "FAILED",
        "machine": machine_info(),
    }
    markdown = (
        f"# Audit benchmark\n\n{days:g} plant days closed loop on the twin, {report.ticks} ticks, {size_mb:.0f} MB recording\n\n"
        f"| audit time (s) | target (s) | verdict |\n|---|---|---|\n| {seconds:.1f} | {TARGET_S:g} | {report.verdict} |\n"
    )
    write_results(out, results, markdown)
    return results
