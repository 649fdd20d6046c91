"""``boiler-ctrl bench audit``: a closed-loop recording of D plant days, then its audit timed, with
the audit's peak memory (target: a 65-day recording audited in under 30 s; any length, and a
1.5 GB file of junk behind a valid header, under 300 MB RSS).

The recording is made by the node graph (``run``), or, with ``synthesise`` (a year on the graph
takes most of an hour), by the same core stages the graph runs (``core.tick``, ``core.gate``)
on the twin without ROS, each tick's messages built by the nodes' own conversions
(``nodes.convert``) and written through the recorder as the graph's recorder writes them: frame,
prediction, solution, decision, command and each node's diagnostics per tick, the run's
identity and the mode at the start. The audit runs in a process of its own so its peak RSS is
its own.
"""

from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from boiler_ctrl.bench import machine_info, write_results

TARGET_S = 30.0  # for 65 days
RSS_TARGET_BYTES = 300 * 2**20
JUNK_BYTES = int(1.5 * 2**30)
AUDIT_CHILD = """
import json, sys, time
from pathlib import Path
from boiler_ctrl.audit import audit_run
start = time.perf_counter()
report = audit_run(Path(sys.argv[1]))
print(json.dumps({"seconds": time.perf_counter() - start, "verdict": report.verdict, "ticks": report.ticks,
                  "failures": report.failures[:5], "gaps": report.gaps[:5]}))
"""


def run(models: Path, out: Path, days: float = 65.0, synthesise: bool = False) -> dict[str, Any]:
    with tempfile.TemporaryDirectory() as scratch:
        run_dir = Path(scratch) / "run"
        started = time.perf_counter()
        if synthesise:
            _synthesise(models, run_dir, days, seed=65)
            made_by = "synthesised (the core stages on the twin, without ROS)"
        else:
            from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

            run_in_process(RunOptions(source="sim", models=models, days=days, seed=65, record=run_dir, mode="ON"))
            made_by = "recorded by the node graph (run --source sim)"
        record_s = time.perf_counter() - started
        size_mb = sum(p.stat().st_size for p in run_dir.iterdir()) / 2**20
        audited, rss = _audit_in_child(run_dir)
        junk_dir = Path(scratch) / "junk"
        _junk(junk_dir)
        junk, junk_rss = _audit_in_child(junk_dir, expect_json=False)
    seconds = float(audited["seconds"])
    results = {
        "days": days,
        "recording": made_by,
        "ticks": audited["ticks"],
        "recording_mb": size_mb,
        "record_wall_s": record_s,
        "audit_s": seconds,
        "audit_peak_rss_mb": rss / 2**20,
        "verdict": audited["verdict"],
        "first_failures": audited["failures"],
        "junk_file_gb": JUNK_BYTES / 2**30,
        "junk_exit_code": junk["exit_code"],
        "junk_peak_rss_mb": junk_rss / 2**20,
        "target_s_65_days": TARGET_S,
        "rss_target_mb": RSS_TARGET_BYTES / 2**20,
        "meets_rss_target": rss < RSS_TARGET_BYTES and junk_rss < RSS_TARGET_BYTES,
        "machine": machine_info(),
    }
    if days <= 65:
        results["meets_time_target"] = seconds < TARGET_S and audited["verdict"] != "FAILED"
    markdown = (
        f"# Audit benchmark\n\n{days:g} plant days closed loop on the twin, {audited['ticks']} ticks, "
        f"{size_mb:.0f} MB recording, {made_by} in {record_s:.0f} s\n\n"
        "| audit time (s) | peak RSS (MB) | verdict | 1.5 GB junk file: exit, peak RSS (MB) |\n|---|---|---|---|\n"
        f"| {seconds:.1f} | {rss / 2**20:.0f} | {audited['verdict']} | {junk['exit_code']}, {junk_rss / 2**20:.0f} |\n"
        f"\nTargets: 65 days in under {TARGET_S:g} s; any length under {RSS_TARGET_BYTES / 2**20:.0f} MB RSS.\n"
    )
    write_results(out, results, markdown)
    return results


def _audit_in_child(run_dir: Path, expect_json: bool = True) -> tuple[dict[str, Any], int]:
    """The audit in a process of its own: its result and its peak RSS (bytes)."""
    if expect_json:
        command = [sys.executable, "-c", AUDIT_CHILD, str(run_dir)]
    else:
        command = [sys.executable, "-m", "boiler_ctrl.commands.cli", "audit", str(run_dir)]
    proc = subprocess.Popen(command, stdout=subprocess.PIPE)
    assert proc.stdout is not None
    output = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)
    code = os.waitstatus_to_exitcode(status)
    result = json.loads(output.decode().strip().splitlines()[-1]) if expect_json else {}
    result["exit_code"] = code
    return result, int(usage.ru_maxrss) * 1024


def _junk(run_dir: Path) -> None:
    """1.5 GB behind a valid MCAP header: one record that claims it all (a sparse file)."""
    from mcap.writer import Writer

    run_dir.mkdir(parents=True)
    path = run_dir / "junk.mcap"
    with path.open("wb") as stream:
        Writer(stream).start(profile="ros2", library="bench")
    with path.open("r+b") as stream:
        stream.seek(0, os.SEEK_END)
        stream.write(struct.pack("<BQ", 0x09, JUNK_BYTES))
        stream.truncate(stream.tell() + JUNK_BYTES)


def _synthesise(models: Path, run_dir: Path, days: float, seed: int) -> None:
    """A closed-loop recording made tick by tick as the graph makes it (see the module's doc)."""
    import numpy as np
    from boiler_ctrl_msgs.msg import ModeState, RunInfo
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from boiler_ctrl import __version__
    from boiler_ctrl.core import topics
    from boiler_ctrl.core.gate import Mode, SetpointGate
    from boiler_ctrl.core.hashing import canonical_json
    from boiler_ctrl.core.reasons import ReasonCode
    from boiler_ctrl.core.setup import load_setup
    from boiler_ctrl.core.tick import Observer, TickSolver
    from boiler_ctrl.io.msgtypes import typestore
    from boiler_ctrl.io.recording import OfferedQos, Recorder, run_attachments
    from boiler_ctrl.nodes.convert import (
        decision_to_msg,
        frame_to_msg,
        msg_to_frame,
        msg_to_gate_input,
        msg_to_received,
        msg_to_tick_input,
        observation_to_msg,
        solution_to_msg,
        time_msg,
    )
    from boiler_ctrl.nodes.parameters import NODE_PARAMETERS
    from boiler_ctrl.twin.plant import BoilerTwin
    from boiler_ctrl.twin.simulate import ticks_for_days

    setup = load_setup(models)
    catalog = setup.catalog
    twin = BoilerTwin(catalog, ticks_for_days(catalog, days), seed)
    observer, solver = Observer(setup), TickSolver(setup)
    gate = SetpointGate(setup.limits, catalog.tick_s, Mode.ON)
    timeout = next(p.default for p in NODE_PARAMETERS["plant_sim"] if p.name == "heartbeat_timeout_ticks")
    instances = {name: f"{name} pid {os.getpid()} bench" for name in ("predictor", "optimizer", "setpoint")}
    tick_qos, state_qos = OfferedQos(20), OfferedQos(1, transient_local=True)
    offered = {t: state_qos if t in (topics.RUN_INFO, topics.MODE) else tick_qos for t in topics.GRAPH_TOPICS}
    attachments = run_attachments(setup.model_text, setup.config.document, dict(setup.catalog.document))
    start_ns = twin.params.start_ns
    recorder = Recorder(run_dir, attachments, start_ns, offered_qos=offered)

    store = typestore()

    def write(topic: str, type_name: str, msg: Any, log_ns: int) -> None:
        # CDR as DDS delivers it to the recorder (rclpy's serialize_message can leave a stray byte)
        recorder.write(
            "/" + topic, type_name, log_ns, bytes(store.serialize_cdr(_to_store(store, msg, type_name), type_name))
        )

    def diagnostics(node: str, message: str, stamp: int, **values: object) -> DiagnosticArray:
        status = DiagnosticStatus(
            level=DiagnosticStatus.OK,
            name=f"/{node}",
            message=message,
            hardware_id="boiler_ctrl",
            values=[KeyValue(key=k, value=str(v)) for k, v in values.items()],
        )
        array = DiagnosticArray(status=[status])
        array.header.stamp = time_msg(stamp)
        return array

    info = RunInfo(
        model_sha256=setup.model_sha256,
        model_json=setup.model_text,
        config_sha256=setup.config_sha256,
        catalog_sha256=setup.catalog_sha256,
        config_json=canonical_json(setup.documents),
        software_version=__version__,
        source="sim",
    )
    info.header.stamp, info.header.frame_id = time_msg(start_ns), instances["predictor"]
    write(topics.RUN_INFO, topics.RUN_INFO_TYPE, info, start_ns)
    mode = ModeState(
        mode=int(Mode.ON), name="ON", reason=ReasonCode.ACTIVATED.text, reason_code=int(ReasonCode.ACTIVATED)
    )
    mode.header.stamp, mode.header.frame_id = time_msg(start_ns), instances["setpoint"]
    write(topics.MODE, topics.MODE_TYPE, mode, start_ns)
    announced: tuple[Any, ...] = (Mode.ON, ())
    command: Any = None
    since = timeout
    diag = "diagnostic_msgs/msg/DiagnosticArray"
    for sequence in range(twin.n_ticks):
        held = command if since < timeout else None
        since += 1
        stamp, values = twin.step(held)
        frame = frame_to_msg(catalog, stamp, sequence, values)
        write(topics.PLANT_FRAME, topics.PLANT_FRAME_TYPE, frame, stamp)
        write(topics.DIAGNOSTICS, diag, diagnostics("plant_sim", "serving", stamp, tick=sequence), stamp)
        observation = observer.observe(msg_to_received(frame, stamp))
        prediction = observation_to_msg(catalog, observation, setup.model_sha256, stamp)
        prediction.header.frame_id = instances["predictor"]
        write(topics.PREDICTION, topics.PREDICTION_TYPE, prediction, stamp)
        write(topics.DIAGNOSTICS, diag, diagnostics("predictor", "predicting", stamp), stamp)
        frame_values = msg_to_frame(catalog, frame).values
        solution = solver.solve(msg_to_tick_input(setup, prediction, frame_values))
        solved = solution_to_msg(catalog, solution, stamp, stamp, observation.input_state)
        solved.header.frame_id = instances["optimizer"]
        write(topics.SOLUTION, topics.SOLUTION_TYPE, solved, stamp)
        write(topics.DIAGNOSTICS, diag, diagnostics("optimizer", solution.reason or "solved", stamp), stamp)
        decision = gate.decide(msg_to_gate_input(catalog, solved, stamp, frame_values[setup.u_cols], None))
        held = gate.mode is Mode.HOLD
        state = (gate.mode, tuple(c.code for c in gate.causes) if held else ())
        if state != announced:  # as the setpoint node: every change of mode or of HOLD's causes, before the decision
            announced = state
            code, why = (
                (gate.hold_code, gate.hold_reason) if held else (ReasonCode.INPUTS_GOOD, ReasonCode.INPUTS_GOOD.text)
            )
            change = ModeState(mode=int(gate.mode), name=gate.mode.name, reason=why, reason_code=int(code))
            change.header.stamp, change.header.frame_id = time_msg(stamp), instances["setpoint"]
            write(topics.MODE, topics.MODE_TYPE, change, stamp)
        decided = decision_to_msg(catalog, decision, stamp, stamp)
        decided.header.frame_id = instances["setpoint"]
        if decision.publish:
            write(topics.SETPOINT, topics.SETPOINT_TYPE, decided, stamp)
            command, since = np.asarray(decision.values), 0
        write(topics.DECISION, topics.SETPOINT_TYPE, decided, stamp)
        write(
            topics.DIAGNOSTICS,
            diag,
            diagnostics("setpoint", decision.reason, stamp, heartbeat=decision.heartbeat),
            stamp,
        )
        recorder.flush()
    recorder.close()


_DTYPES = {"bool": "bool", "byte": "uint8", "char": "uint8", "float32": "float32", "float64": "float64"}


def _to_store(store: Any, msg: Any, typename: str) -> Any:
    """An rclpy message as the rosbags type of the same definition (for its serializer)."""
    import numpy as np
    from rosbags.interfaces import Nodetype

    def value(v: Any, kind: int, detail: Any) -> Any:
        if kind == Nodetype.NAME:
            return _to_store(store, v, detail)
        if kind == Nodetype.BASE:
            return v[0] if isinstance(v, bytes) else v  # rclpy's byte is bytes, rosbags' an int
        (element_kind, element), _ = detail
        if element_kind == Nodetype.NAME:
            return [_to_store(store, x, element) for x in v]
        base = element[0]
        if base == "string":
            return list(v)
        dtype = _DTYPES.get(base, base)
        return (
            np.frombuffer(bytes(v), dtype=np.uint8).astype(dtype)
            if isinstance(v, bytes)
            else np.asarray(v, dtype=dtype)
        )

    fields = store.fielddefs[typename][1]
    return store.types[typename](**{name: value(getattr(msg, name), kind, detail) for name, (kind, detail) in fields})
