"""``boiler-ctrl bench dcs``: the DCS closed loop as a real DCS drives it, N runs with random start.

Each run starts the DCS side (``nodes.dcs_sim``, the twin, its own process) at a random moment
relative to the controller, without waiting for it: tags published before the controller's
subscriptions match are lost, as on a real network, and tags trickle in one by one. Per run:

* in phase: every frame the controller saw holds, for every value it calls good, the DCS's value
  of the scan it is stamped with, and every command the DCS took answered the scan it came in;
* the largest move the plant applied in one scan, in move limits (what it had before the command
  against the command), and the ticks supervised (scans with a supervisory command applied);
* the audit's verdict and its plant-side view of the recording.

The controller runs as ``boiler-ctrl run --source dcs`` and is stopped with Ctrl-C when the DCS
side is done, as an engineer would; so every run also shows the shutdown leaves a closed,
auditable recording.
"""

from __future__ import annotations

import json
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.audit import audit_run
from boiler_ctrl.bench import machine_info, write_results
from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore_for
from boiler_ctrl.io.recording import recording_files
from boiler_ctrl.nodes.common import die_with_parent
from boiler_ctrl.nodes.dcs_sim import applied_moves

START_DELAY_S = (0.0, 3.0)  # the DCS side begins this long (uniform) after the controller is launched


def run(models: Path, out: Path, runs: int = 20, days: float = 3.0, seed: int = 1) -> dict[str, Any]:
    catalog = load_catalog()
    ticks = round(days * 86_400 / catalog.tick_s)
    rng = random.Random(seed)
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        for i in range(runs):
            delay = rng.uniform(*START_DELAY_S)
            print(f"== run {i + 1} of {runs}: {ticks} ticks, the DCS starts after {delay:.2f} s", flush=True)
            rows.append(_one_run(models, Path(scratch) / f"r{i}", ticks, seed + i, delay, catalog.max_move_per_tick))
    results = {
        "runs": rows,
        "ticks_per_run": ticks,
        "in_phase": sum(r["in_phase"] for r in rows),
        "largest_plant_move_moves": max(r["largest_plant_move_moves"] for r in rows),
        "ticks_supervised": sum(r["ticks_supervised"] for r in rows),
        "audits_failed": sum(r["audit"] == "FAILED" for r in rows),
        "machine": machine_info(),
    }
    write_results(out, results, _markdown(results, runs))
    return results


def _one_run(models: Path, work: Path, ticks: int, seed: int, delay: float, max_move: np.ndarray) -> dict[str, Any]:
    """The controller as an engineer runs it (``boiler-ctrl run``), stopped with Ctrl-C once the
    DCS side has served its scans (how many reached the controller depends on the start)."""
    work.mkdir(parents=True)
    report_file = work / "dcs.json"
    command = [sys.executable, "-m", "boiler_ctrl.nodes.dcs_sim", "--ticks", str(ticks), "--seed", str(seed)]
    plant = subprocess.Popen(
        [*command, "--start-delay-s", f"{delay:.3f}", "--report", str(report_file)],
        preexec_fn=die_with_parent,  # noqa: PLW1509 (single-threaded parent)
    )
    run = ["run", "--source", "dcs", "--sim-time", "--mode", "ON", "--models", str(models)]
    controller = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "boiler_ctrl.commands.cli",
            *run,
            "--record",
            str(work / "run"),
            "--wall-limit-s",
            str(60.0 + ticks),
        ],
        stdout=subprocess.PIPE,
        text=True,
        preexec_fn=die_with_parent,  # noqa: PLW1509 (single-threaded parent)
    )
    try:
        plant.wait(timeout=60.0 + ticks)
    finally:
        time.sleep(1.0)  # the last command and decision reach the recorder
        controller.send_signal(signal.SIGINT)
        out, _ = controller.communicate(timeout=120)
        if plant.poll() is None:
            plant.kill()
    served = int(out.split(" ticks served")[0].split()[-1]) if " ticks served" in out else 0
    dcs = json.loads(report_file.read_text())
    moves = applied_moves(dcs, max_move)
    mixed = _frames_from_other_scans(dcs, work / "run")
    late = sum(not s["command_answers_scan"] for s in dcs["scans"] if "command_answers_scan" in s)
    refused = sum("command_refused_stale" in s for s in dcs["scans"])  # in flight at a new scan, refused by echo
    audit = audit_run(work / "run")
    return {
        "seed": seed,
        "start_delay_s": delay,
        "ticks_served": served,
        "ticks_supervised": int(moves.size),
        "largest_plant_move_moves": float(moves.max(initial=0.0)),
        "frames_with_values_from_another_scan": mixed,
        "commands_not_answering_their_scan": late,
        "commands_refused_as_stale": refused,
        "in_phase": mixed == 0 and late == 0,
        "audit": audit.verdict,
        "audit_plant_side": audit.plant_side,
    }


def _frames_from_other_scans(dcs: dict[str, Any], run_dir: Path) -> int:
    """Frames holding a good value that is not the DCS's value of the scan they are stamped with."""
    scans = {s["stamp_ns"]: np.array(s["frame"]) for s in dcs["scans"]}
    mixed = 0
    for path in recording_files(run_dir):
        scan = scan_mcap(path)
        store = typestore_for(scan.definitions)
        for m in scan.messages:
            if topics.relative(m.topic) != topics.PLANT_FRAME:
                continue
            frame = store.deserialize_cdr(m.data, m.schema)
            stamp = int(frame.header.stamp.sec) * NS_PER_S + int(frame.header.stamp.nanosec)
            good = np.asarray(frame.quality) == 0
            if stamp not in scans or np.any(good & (np.asarray(frame.values) != scans[stamp])):
                mixed += 1
    return mixed


def _markdown(results: dict[str, Any], runs: int) -> str:
    lines = [
        "# DCS closed loop, random start timing",
        "",
        f"{runs} runs of {results['ticks_per_run']} ticks; the DCS side starts 0-3 s after the controller, "
        "never waits for it, and trickles its tags in one by one.",
        "",
        "| run | start delay (s) | ticks served | supervised | largest plant move (limits) | mixed frames | late commands | refused as stale | in phase | audit |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for i, r in enumerate(results["runs"]):
        lines.append(
            f"| {i + 1} | {r['start_delay_s']:.2f} | {r['ticks_served']} | {r['ticks_supervised']} | "
            f"{r['largest_plant_move_moves']:.3f} | {r['frames_with_values_from_another_scan']} | "
            f"{r['commands_not_answering_their_scan']} | {r['commands_refused_as_stale']} | "
            f"{'yes' if r['in_phase'] else 'NO'} | {r['audit']} |"
        )
    lines += [
        "",
        f"Started in phase: {results['in_phase']} of {runs}. Largest plant-side move: "
        f"{results['largest_plant_move_moves']:.3f} move limits. Ticks supervised: {results['ticks_supervised']}. "
        f"Audits failed: {results['audits_failed']}.",
        "",
    ]
    return "\n".join(lines)
