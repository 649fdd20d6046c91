"""``boiler-ctrl bench graph``: frame-to-decision latency (paced), the most ticks per second in an
as-fast-as-possible closed loop (one process, and one process per node), resident memory.

Latency is measured by the source: from publishing a frame to receiving the decision that
answers it (wall clock), so it covers the predictor, the optimizer, the setpoint gate and the
recorder. The cost of the signed command path is measured where it is paid, per command: the
setpoint node's signature and the twin's check of it (ed25519, ``core.command_auth``; a DCS bridge
checks the same way). Targets: p99 latency under 20 ms, at least 300 ticks/s in one process,
under 300 MB, signing and checking a command under 1 ms.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.bench import machine_info, write_results

TARGET_P99_S, TARGET_TICKS_PER_S, TARGET_RSS_MB, TARGET_SIGN_VERIFY_S = 0.020, 300.0, 300.0, 0.001


def signing_cost(sign_s: list[float], verify_s: list[float]) -> dict[str, float]:
    """Per command (in the order sent and checked): signing, checking, and both."""
    n = min(len(sign_s), len(verify_s))
    both = np.asarray(sign_s[:n]) + np.asarray(verify_s[:n])
    if not n:
        return {"commands": 0}
    return {
        "commands": n,
        "sign_p50_s": float(np.percentile(sign_s, 50)),
        "verify_p50_s": float(np.percentile(verify_s, 50)),
        "sign_verify_p50_s": float(np.percentile(both, 50)),
        "sign_verify_p99_s": float(np.percentile(both, 99)),
        "sign_verify_max_s": float(both.max()),
    }


def run(
    models: Path, out: Path, days: float = 7.0, paced_ticks: int = 500, paced_interval_s: float = 0.02
) -> dict[str, Any]:
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process, run_processes

    results: dict[str, Any] = {"machine": machine_info()}
    with tempfile.TemporaryDirectory() as scratch:
        tmp = Path(scratch)
        paced = run_in_process(
            RunOptions(
                source="sim",
                models=models,
                days=paced_ticks * 432 / 86_400,
                seed=11,
                speed=432 / paced_interval_s,
                record=tmp / "paced",
                mode="ON",
            )
        )
        lat = np.asarray(paced.latencies_s)
        results["paced"] = {
            "ticks": paced.ticks,
            "tick_interval_s": paced_interval_s,
            "latency_p50_s": float(np.percentile(lat, 50)),
            "latency_p99_s": float(np.percentile(lat, 99)),
            "latency_max_s": float(lat.max()),
        }
        fast = run_in_process(
            RunOptions(source="sim", models=models, days=days, seed=12, record=tmp / "fast", mode="ON")
        )
        results["one_process"] = {
            "ticks": fast.ticks,
            "ticks_per_s": fast.ticks_per_s,
            "rss_mb": fast.rss_bytes / 2**20,
            "latency_p99_s": float(np.percentile(fast.latencies_s, 99)),
        }
        results["signing"] = signing_cost(paced.sign_s + fast.sign_s, paced.verify_s + fast.verify_s)
        from boiler_ctrl.io.command_keys import make_command_keys

        private, _ = make_command_keys(tmp / "keys")  # processes sign with keys from files
        procs = run_processes(
            RunOptions(
                source="sim",
                models=models,
                days=min(days, 2.0),
                seed=13,
                record=tmp / "procs",
                stats_file=tmp / "stats.json",
                mode="ON",
                command_key=private,
            )
        )
        results["processes"] = {
            "ticks": procs.ticks,
            "ticks_per_s": procs.ticks_per_s,
            "rss_mb": procs.rss_bytes / 2**20,
            "restarts": procs.restarts,
        }
    results["targets"] = {
        "p99_latency_under_20ms": results["paced"]["latency_p99_s"] < TARGET_P99_S,
        "ticks_per_s_one_process_at_least_300": results["one_process"]["ticks_per_s"] >= TARGET_TICKS_PER_S,
        "rss_under_300mb": results["one_process"]["rss_mb"] < TARGET_RSS_MB,
        "sign_verify_p99_under_1ms": results["signing"].get("sign_verify_p99_s", np.inf) < TARGET_SIGN_VERIFY_S,
    }
    p, o, m, g = results["paced"], results["one_process"], results["processes"], results["signing"]
    signing = (
        f"| sign + verify per command, p50 / p99 / max ({g['commands']} commands; sign p50 "
        f"{g['sign_p50_s'] * 1e6:.0f} us, verify p50 {g['verify_p50_s'] * 1e6:.0f} us) | "
        f"{g['sign_verify_p50_s'] * 1e3:.3f} / {g['sign_verify_p99_s'] * 1e3:.3f} / {g['sign_verify_max_s'] * 1e3:.3f} ms "
        "| < 1 ms |"
        if g["commands"]
        else "| sign + verify per command | no command measured | < 1 ms |"
    )
    markdown = "\n".join(
        [
            "# Graph benchmark",
            "",
            "| measure | value | target |",
            "|---|---|---|",
            f"| frame-to-decision latency p50 / p99, paced at {paced_interval_s * 1e3:g} ms per tick ({p['ticks']} ticks) | "
            f"{p['latency_p50_s'] * 1e3:.2f} / {p['latency_p99_s'] * 1e3:.2f} ms | p99 < 20 ms |",
            f"| ticks per second, one process, as fast as possible ({o['ticks']} ticks) | {o['ticks_per_s']:.0f} | >= 300 |",
            f"| ticks per second, one process per node ({m['ticks']} ticks) | {m['ticks_per_s']:.0f} | |",
            f"| resident memory, one process | {o['rss_mb']:.0f} MB | < 300 MB |",
            f"| resident memory, all node processes | {m['rss_mb']:.0f} MB | |",
            signing,
            "",
            f"Targets: {results['targets']}",
            "",
        ]
    )
    write_results(out, results, markdown)
    return results
