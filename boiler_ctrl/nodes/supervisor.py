"""``boiler-ctrl run --processes``: one process per node, each its console script, supervised.

A node that dies is restarted (its state restored from files: the predictor's compensation, the
recorder continuing in a new file, the setpoint node's counts); one that refuses its
configuration (exit 2) is not, and neither is one that keeps dying. Ctrl-C or SIGTERM stops the
frames' side first, so the controller can decide and record what is in flight, then the rest.
"""

from __future__ import annotations

import json
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.io.recording import discard_unused_recording
from boiler_ctrl.nodes.common import EXIT_REFUSED, die_with_parent
from boiler_ctrl.nodes.options import (
    CONTROLLER_NODES,
    SOURCE_NODES,
    RunOptions,
    RunReport,
    namespace_args,
    ros_args,
    rss_bytes,
)

PROCESS_SETTLE_S = 1.0  # between stopping the frames' source and the controller
START_GRACE_S = 1.0  # let the controller's nodes come up before the source


def run_processes(options: RunOptions, max_restarts: int = 5) -> RunReport:
    """One process per node; a node that dies is restarted (its state restored from files)."""
    options = replace(options, processes=True)  # (the command keys must come from files)
    prepared = options.prepare()
    _refuse_if_occupied(options.namespace)
    report = RunReport(tick_wall_s=prepared.tick_wall_s, speed=options.speed)
    new_recording = options.record is not None and not Path(options.record).exists()
    params = prepared.parameters
    scratch = Path(tempfile.mkdtemp(prefix="boiler_ctrl_run_"))
    served = scratch / "setpoint.json"
    params["setpoint"].update(autostart=True, stats_file=str(served))
    if "dcs_bridge" in params:
        params["dcs_bridge"]["stats_file"] = str(scratch / "dcs_bridge.json")
    if "recorder" in params:
        params["recorder"].update(autostart=True, record_append=True)  # a restart continues in a new file
    for name in ("plant_sim", "sensor_replay"):
        if name in params:
            params[name]["exit_when_done"] = True
    scripts = {name: [sys.executable, "-m", f"boiler_ctrl.nodes.{name}"] for name in params}
    started = time.monotonic()
    procs: dict[str, subprocess.Popen[bytes]] = {}

    def spawn(name: str) -> None:
        procs[name] = subprocess.Popen(
            [*scripts[name], *ros_args(params[name]), *namespace_args(options.namespace)],
            preexec_fn=die_with_parent,  # noqa: PLW1509 (single-threaded parent)
        )

    stop = False

    def on_signal(signum: int, _frame: Any) -> None:
        nonlocal stop
        stop = True

    previous = {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    source_name = next((n for n in ("plant_sim", "sensor_replay") if n in params), None)
    failed = True
    try:
        for name in (*CONTROLLER_NODES, "recorder"):
            if name in params:
                spawn(name)
        time.sleep(START_GRACE_S)
        for name in params:
            if name not in procs:
                spawn(name)
        killed = False
        while not stop:
            if options.wall_limit_s and time.monotonic() - started > options.wall_limit_s:
                break
            if options.ticks and _read_json(served).get("ticks", 0) >= options.ticks:
                break
            if options.kill and not killed and _read_json(options.stats_file).get("ticks", 0) >= options.kill[1]:
                procs[options.kill[0]].send_signal(signal.SIGKILL)  # fault campaign: an abrupt crash
                killed = True
            report.rss_bytes = max(report.rss_bytes, sum(rss_bytes(p.pid) for p in procs.values() if p.poll() is None))
            stop = _watch(procs, spawn, source_name, report, max_restarts)
            time.sleep(0.1)
        failed = False
    finally:
        # the frames' side first, so the controller can decide and record what is in flight
        sources = [p for name, p in procs.items() if name in SOURCE_NODES]
        if _interrupt(sources):
            time.sleep(PROCESS_SETTLE_S)
        _interrupt([p for name, p in procs.items() if name not in SOURCE_NODES])
        for s, handler in previous.items():
            signal.signal(s, handler)
        report.wall_s = time.monotonic() - started
        report.ticks, report.commands = (int(_read_json(served).get(k, 0)) for k in ("ticks", "commands"))
        report.bridge = {k: int(v) for k, v in _read_json(scratch / "dcs_bridge.json").items()}
        stats = _read_json(options.stats_file)
        if stats and not stats.get("running"):
            report.ticks_per_s, report.timeouts = float(stats["ticks_per_s"]), int(stats["timeouts"])
            report.latencies_s = list(stats["latencies_s"])
        shutil.rmtree(scratch, ignore_errors=True)
        if failed and new_recording and options.record is not None:
            discard_unused_recording(Path(options.record))
    return report


def _refuse_if_occupied(namespace: str) -> None:
    """The launcher's own look at the namespace before any node process starts."""
    import rclpy
    from rclpy.signals import SignalHandlerOptions

    from boiler_ctrl.nodes.occupancy import refuse_if_occupied

    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    try:
        refuse_if_occupied(namespace)
    finally:
        rclpy.try_shutdown()


def _interrupt(procs: list[subprocess.Popen[bytes]]) -> bool:
    """SIGINT each running process and wait for it (killed after 10 s); True if any was running."""
    running = [p for p in procs if p.poll() is None]
    for proc in running:
        proc.send_signal(signal.SIGINT)
    for proc in procs:
        try:
            proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            proc.kill()
    return bool(running)


def _watch(
    procs: dict[str, subprocess.Popen[bytes]],
    spawn: Any,
    source_name: str | None,
    report: RunReport,
    max_restarts: int,
) -> bool:
    """Restart what died; True when the source finished. Raises ConfigError for a node that
    refused its configuration (exit 2) or keeps dying."""
    for name, proc in list(procs.items()):
        code = proc.poll()
        if code is None:
            continue
        if name == source_name and code == 0:
            return True
        if code == EXIT_REFUSED:
            raise ConfigError(f"node {name} refused to start on its configuration (see its message); not restarted")
        if report.restarts.get(name, 0) >= max_restarts:
            raise ConfigError(f"node {name} keeps dying (exit {code}); gave up after {max_restarts} restarts")
        report.restarts[name] = report.restarts.get(name, 0) + 1
        print(f"boiler-ctrl run: node {name} exited with {code}; restarting", file=sys.stderr)
        spawn(name)
    return False


def _read_json(path: Path | str | None) -> dict[str, Any]:
    """A small JSON file another process writes now and then ({} when absent or half-written)."""
    try:
        return dict(json.loads(Path(path).read_text())) if path else {}
    except (OSError, ValueError):
        return {}
