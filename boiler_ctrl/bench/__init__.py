"""Benchmarks (``boiler-ctrl bench ...``): each reports what it measured, as JSON and Markdown.

Speed targets are measured here, never in timed tests. Imports ``core``, ``io``, ``twin``, ``audit``
and ``nodes`` (the graph benchmarks run the launcher).
"""

from __future__ import annotations

import json
import platform
from pathlib import Path
from typing import Any

import numpy as np


def machine_info() -> dict[str, Any]:
    import os

    return {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()}


def percentiles_s(samples_s: list[float] | np.ndarray) -> dict[str, float]:
    array = np.asarray(samples_s, dtype=float)
    return {
        "median_s": float(np.median(array)),
        "p99_s": float(np.percentile(array, 99)),
        "max_s": float(array.max()),
        "n": int(array.size),
    }


def write_results(out: Path, results: dict[str, Any], markdown: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    (out / "results.json").write_text(json.dumps(results, indent=2, sort_keys=True) + "\n")
    (out / "results.md").write_text(markdown)
