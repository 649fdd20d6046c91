"""``boiler-ctrl bench twin``: how long the twin takes for a 65-day history (target: under 10 s)."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from boiler_ctrl.bench import machine_info, write_results
from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.twin.simulate import simulate_history

TARGET_S = 10.0


def run(catalog: Catalog, out: Path, days: float = 65.0, repeats: int = 3) -> dict[str, Any]:
    timings = []
    frames = 0
    for seed in range(repeats):
        start = time.perf_counter()
        frames = len(simulate_history(catalog, days, seed=seed))
        timings.append(time.perf_counter() - start)
    best, worst = min(timings), max(timings)
    results = {
        "days": days,
        "frames": frames,
        "seconds_best": best,
        "seconds_worst": worst,
        "target_s": TARGET_S,
        "meets_target": worst < TARGET_S,
        "machine": machine_info(),
    }
    markdown = (
        f"# Twin benchmark\n\n{days:g} plant days, {frames} frames, simulated {repeats} times (one process, one core)\n\n"
        f"| best (s) | worst (s) | target (s) | meets |\n|---|---|---|---|\n"
        f"| {best:.2f} | {worst:.2f} | {TARGET_S:g} | {'yes' if worst < TARGET_S else 'NO'} |\n"
    )
    write_results(out, results, markdown)
    return results
