"""``boiler-ctrl audit RUN_DIR``: prove every setpoint of a recording from the recording alone.

1. Integrity: the model and configuration attachments parse, the model's content hash holds, and
   both hashes equal those the running controller announced on /controller/run_info.
2. Re-decision: the recorded frames are fed, in recorded order, through a fresh predictor,
   compensator and OSQP controller built from the recorded model and configuration. Each recorded
   prediction must match to ``PREDICTION_TOL`` (relative), each solution's values to
   ``SOLUTION_TOL_MOVES`` of a move limit and its objective to ``OBJECTIVE_TOL`` (relative), and
   each tick's decision must follow from the recorded solution and mode.
3. Commands: every published command lies inside bounds and move limits of the frame it answers,
   meets the configured sums, was published in mode ON, and equals the solution it came from;
   every tick that published nothing carries its reason.
4. Gaps, mode changes, restarts and how the recording ended (a crash-truncated MCAP is read
   directly, up to its last complete message) are listed.

Exit status: 0 verified, 3 verified with gaps (cut off, missing ticks, restarts), 4 failed.
"""

from __future__ import annotations

import base64
import html
import io
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl import topics
from boiler_ctrl.catalog import Catalog, catalog_from_document
from boiler_ctrl.config import ControllerConfig, config_from_document
from boiler_ctrl.errors import BoilerCtrlError, RecordingError
from boiler_ctrl.features import usable_mask
from boiler_ctrl.history import NS_PER_S
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore
from boiler_ctrl.kpis import plant_kpis
from boiler_ctrl.model import LinearModelSet, model_from_json_text
from boiler_ctrl.predictor import OnlinePredictor
from boiler_ctrl.qp import OsqpController, TickProblem, objective_value
from boiler_ctrl.recording import ATTACHMENT_CONFIG, ATTACHMENT_MODEL, recording_files
from boiler_ctrl.setpoint import Mode, SetpointGate
from boiler_ctrl.validation import FrameValidator, InputState

PREDICTION_TOL = 1e-9
SOLUTION_TOL_MOVES = 1e-3
OBJECTIVE_TOL = 1e-4
EXIT_VERIFIED, EXIT_GAPS, EXIT_FAILED = 0, 3, 4


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


@dataclass
class AuditReport:
    run_dir: str
    ending: str = ""
    complete: bool = False
    failures: list[str] = field(default_factory=list)
    gaps: list[str] = field(default_factory=list)
    mode_changes: list[str] = field(default_factory=list)
    restarts: list[str] = field(default_factory=list)
    first_difference: str = ""
    ticks: int = 0
    commands: int = 0
    status_counts: dict[str, int] = field(default_factory=dict)
    kpis: dict[str, float] = field(default_factory=dict)
    tolerances: dict[str, float] = field(
        default_factory=lambda: {
            "prediction_relative": PREDICTION_TOL,
            "solution_moves": SOLUTION_TOL_MOVES,
            "objective_relative": OBJECTIVE_TOL,
        }
    )
    series: dict[str, Any] = field(default_factory=dict, repr=False)

    @property
    def verdict(self) -> str:
        if self.failures:
            return "FAILED"
        return "VERIFIED_WITH_GAPS" if (self.gaps or self.restarts or not self.complete) else "VERIFIED"

    @property
    def exit_code(self) -> int:
        return {"VERIFIED": EXIT_VERIFIED, "VERIFIED_WITH_GAPS": EXIT_GAPS}.get(self.verdict, EXIT_FAILED)

    def document(self) -> dict[str, Any]:
        return {
            "run_dir": self.run_dir,
            "verdict": self.verdict,
            "exit_code": self.exit_code,
            "recording_ending": self.ending,
            "recording_complete": self.complete,
            "failures": self.failures,
            "first_difference": self.first_difference,
            "gaps": self.gaps,
            "mode_changes": self.mode_changes,
            "restarts": self.restarts,
            "ticks": self.ticks,
            "commands": self.commands,
            "ticks_per_status": self.status_counts,
            "kpis": self.kpis,
            "tolerances": self.tolerances,
        }


def _scan_run(report: AuditReport, run_dir: Path) -> tuple[list[Any], dict[str, bytes], bool]:
    """Messages and attachments of every file of the run, in order; complete when the last is."""
    files = recording_files(run_dir)
    if not files:
        raise RecordingError(f"{run_dir}: no .mcap file in the recording")
    messages: list[Any] = []
    attachments: dict[str, bytes] = {}
    complete = False
    for i, path in enumerate(files):
        scan = scan_mcap(path)
        messages += scan.messages
        attachments = {**scan.attachments, **attachments}  # the first file's identity rules
        complete = scan.complete
        if i < len(files) - 1:
            report.restarts.append(
                f"recorder restarted: {path.name} {scan.ending}; recording continues in {files[i + 1].name}"
            )
        report.ending = f"{path.name}: {scan.ending}"
        if not scan.complete:
            report.gaps.append(f"{path.name} {scan.ending}")
    return messages, attachments, complete


def _load_identity(
    report: AuditReport, attachments: dict[str, bytes]
) -> tuple[Catalog, ControllerConfig, LinearModelSet, str] | None:
    try:
        model_text = attachments[ATTACHMENT_MODEL].decode()
        config_doc = json.loads(attachments[ATTACHMENT_CONFIG])
    except (KeyError, ValueError) as err:
        report.failures.append(f"integrity: model or configuration attachment missing or unreadable ({err})")
        return None
    try:
        catalog = catalog_from_document(config_doc["catalog"], source="recording catalog")
        config = config_from_document(config_doc["controller"], catalog, source="recording configuration")
        model = model_from_json_text(model_text, "recording model attachment")
        model.check_catalog(catalog, "recording model attachment")
    except (BoilerCtrlError, KeyError) as err:
        report.failures.append(f"integrity: {err}")
        return None
    return catalog, config, model, model_text


def audit_run(run_dir: Path) -> AuditReport:
    """Audit one recording. Raises RecordingError only when there is no MCAP to read at all."""
    run_dir = Path(run_dir)
    report = AuditReport(run_dir=str(run_dir))
    messages, attachments, report.complete = _scan_run(report, run_dir)
    if not (run_dir / "metadata.yaml").is_file():
        report.gaps.append("no metadata.yaml: the recorder did not close (crash); read the MCAP directly")
    identity = _load_identity(report, attachments)
    if identity is None:
        return report
    catalog, config, model, _ = identity
    store = typestore()
    stream: list[tuple[str, Any, int]] = []
    for m in messages:
        try:
            stream.append((m.topic, store.deserialize_cdr(m.data, m.schema), m.log_time_ns))
        except Exception as err:  # a corrupt message payload must not end the audit
            report.failures.append(f"{m.topic}: message at byte {m.end_offset} does not decode ({type(err).__name__})")
    _check_run_info(report, stream, model, config)
    _redecide(report, stream, catalog, config, model)
    return report


def _check_run_info(
    report: AuditReport, stream: list[tuple[str, Any, int]], model: LinearModelSet, config: ControllerConfig
) -> None:
    infos = [msg for topic, msg, _ in stream if topic == topics.RUN_INFO]
    if not infos:
        report.failures.append("integrity: no /controller/run_info in the recording; the model in force is unknown")
    for i, info in enumerate(infos):
        if info.model_sha256 != model.sha256:
            report.failures.append(
                f"integrity: run_info {i} announces model {info.model_sha256[:12]}, the attachment is {model.sha256[:12]}"
            )
        if info.config_sha256 != config.sha256:
            report.failures.append(
                f"integrity: run_info {i} announces configuration {info.config_sha256[:12]}, the attachment is {config.sha256[:12]}"
            )


def _close(a: np.ndarray, b: np.ndarray, rel: float) -> bool:
    return bool(np.all(np.abs(a - b) <= rel * np.maximum(1.0, np.abs(b))))


def _redecide(
    report: AuditReport,
    stream: list[tuple[str, Any, int]],
    catalog: Catalog,
    config: ControllerConfig,
    model: LinearModelSet,
) -> None:
    """Pass 1 re-derives predictions and solutions in recorded order; pass 2 checks every decision
    and command against them. Messages are keyed by (source stamp, occurrence), so a repeated or
    backwards stamp is told apart from the tick it copies."""
    predictor = OnlinePredictor(model, catalog, config.compensation_window)
    controller = OsqpController(config, catalog, predictor.affine.gain, model.validity)
    builder = controller.builder
    validator = FrameValidator(catalog, config.inputs)
    u_cols, y_cols = catalog.columns(catalog.controllables), catalog.columns(catalog.targets)
    seen: dict[tuple[str, int], int] = {}
    frames: dict[tuple[int, int], np.ndarray] = {}
    problems: dict[tuple[int, int], TickProblem] = {}
    recomputed: dict[tuple[int, int], Any] = {}
    solutions: dict[tuple[int, int], Any] = {}
    recorded_predictions: set[tuple[int, int]] = set()
    late: list[tuple[str, Any, tuple[int, int]]] = []
    series: dict[str, list[Any]] = {
        "stamps": [],
        "predicted": [],
        "actual": [],
        "objective": [],
        "command_stamps": [],
        "commands": [],
    }
    last_stamp: int | None = None
    pending_offset: np.ndarray | None = None
    predictor_instance: str | None = None
    optimizer_instance: str | None = None
    after_restart = False

    def key(topic: str, stamp: int) -> tuple[int, int]:
        n = seen.get((topic, stamp), 0)
        seen[(topic, stamp)] = n + 1
        return stamp, n

    def differ(stamp: int, what: str) -> None:
        if not report.first_difference:
            report.first_difference = f"tick {_iso(stamp)}: {what}"
        report.failures.append(f"re-decision differs at {_iso(stamp)}: {what}")

    # Frames come from one publisher, so their recorded order is the order the predictor saw.
    # Every other message is attached to the frame it answers, (stamp, occurrence), because
    # across processes a prediction may be recorded before its frame.
    frame_stream: list[tuple[Any, int]] = []  # (frame, log time) in recorded order
    attached: dict[tuple[str, int, int], tuple[Any, int]] = {}
    for topic, msg, log_time in stream:
        if topic == topics.PLANT_FRAME:
            frame_stream.append((msg, log_time))
        elif topic in (topics.PREDICTION, topics.SOLUTION, topics.DECISION, topics.SETPOINT):
            attached[(topic, *key(topic, _ns(msg.source_stamp)))] = (msg, log_time)
    seen.clear()
    tick_stream: list[tuple[str, Any, int]] = []
    for msg, log_time in frame_stream:
        stamp, n = key("frame order", _ns(msg.header.stamp))
        # a frame with no prediction at all was never seen by the predictor (down, not yet up):
        # the replay must not see it either, exactly as the predictor did not; a solution proves
        # the predictor answered it even when the recorder missed the prediction
        seen_by_predictor = (topics.PREDICTION, stamp, n) in attached or (topics.SOLUTION, stamp, n) in attached
        tick_stream.append((topics.PLANT_FRAME if seen_by_predictor else "unseen frame", msg, log_time))
        for other in (topics.PREDICTION, topics.SOLUTION, topics.DECISION, topics.SETPOINT):
            found = attached.pop((other, stamp, n), None)
            if found is not None:
                tick_stream.append((other, *found))
    tick_stream += [(other, *found) for (other, _, _), found in attached.items()]  # frames the recording lost
    seen.clear()

    for topic, msg, log_time in tick_stream:
        if topic == topics.PLANT_FRAME:
            stamp = _ns(msg.header.stamp)
            k = key(topic, stamp)
            quality = np.frombuffer(bytes(msg.quality), dtype=np.uint8)
            # the same validation the predictor ran, with the recorder's clock as "now"
            checked = validator.check(tuple(msg.names), np.asarray(msg.values, dtype=float), quality, stamp, log_time)
            values = checked.values
            if last_stamp is not None and stamp - last_stamp > 1.5 * catalog.tick_s * NS_PER_S and report.restarts:
                # frames lost while the recorder restarted: the predictor saw them, the replay cannot
                after_restart = True
            if last_stamp is not None and stamp - last_stamp > 1.5 * catalog.tick_s * NS_PER_S:
                report.gaps.append(
                    f"{(stamp - last_stamp) / NS_PER_S:.0f} s between frames at {_iso(last_stamp)} and {_iso(stamp)}"
                )
            last_stamp = stamp if last_stamp is None else max(stamp, last_stamp)
            frames[k] = values
            if pending_offset is not None and np.isfinite(values).all():
                series["stamps"].append(stamp)
                series["predicted"].append(predictor.affine.gain @ values[u_cols] + pending_offset)
                series["actual"].append(values[y_cols])
            usable = checked.state is InputState.GOOD and bool(usable_mask(values, catalog)[0])
            prediction = predictor.observe(stamp, values, usable)
            recomputed[k] = prediction
            pending_offset = prediction.offset if prediction is not None else None
            report.ticks += 1
        elif topic == "unseen frame":
            frames[key(topics.PLANT_FRAME, _ns(msg.header.stamp))] = np.asarray(msg.values, dtype=float)
            report.ticks += 1
        elif topic == topics.PREDICTION:
            if predictor_instance is not None and msg.header.frame_id != predictor_instance:
                # the predictor restarted: its compensation came from a state file that is not in
                # the recording, so from here on only the model part is re-derived
                after_restart = True
                report.restarts.append(
                    f"predictor restarted ({msg.header.frame_id}); compensation taken as recorded from there on"
                )
            predictor_instance = msg.header.frame_id
            source = _ns(msg.source_stamp)
            k = key(topic, source)
            recorded_predictions.add(k)
            ours = recomputed.get(k, "absent")
            recorded_offset = np.asarray(msg.offset, dtype=float)
            if isinstance(ours, str):
                if report.restarts or not report.complete:
                    report.gaps.append(f"prediction at {_iso(source)} for a frame lost in a restart or cut")
                else:
                    differ(source, "prediction for a frame that is not in the recording")
                continue
            if ours is None:
                if msg.valid and not after_restart:
                    differ(source, "recorded a prediction where the replay has none (window or unusable frame)")
            elif not msg.valid:
                if not after_restart:
                    differ(source, f"recorded no prediction ({msg.reason}) where the replay has one")
            else:
                recorded = recorded_offset - np.asarray(msg.compensation) if after_restart else recorded_offset
                replay = ours.model_offset if after_restart else ours.offset
                same = _close(recorded, replay, PREDICTION_TOL)
                if not after_restart:
                    same = same and _close(np.asarray(msg.compensation), ours.compensation, PREDICTION_TOL)
                if not same:
                    worst = int(np.argmax(np.abs(recorded - replay)))
                    differ(
                        source,
                        f"prediction of {catalog.targets[worst]}: recorded offset {recorded[worst]:.9g}, replay {replay[worst]:.9g}",
                    )
            if msg.valid and k in frames:
                frame = frames[k]
                # each stage is re-derived from the recorded input of that stage
                problems[k] = TickProblem(recorded_offset, frame[u_cols], frame)
        elif topic == topics.SOLUTION:
            if optimizer_instance is not None and msg.header.frame_id != optimizer_instance:
                report.restarts.append(f"optimizer restarted ({msg.header.frame_id})")
            optimizer_instance = msg.header.frame_id
            source = _ns(msg.source_stamp)
            k = key(topic, source)
            solutions[k] = msg
            problem = problems.get(k)
            if problem is None:
                if msg.accepted and k not in recorded_predictions:
                    # the recorder missed the prediction (a node restarting and DDS matching anew):
                    # this tick cannot be re-derived, but its command is still checked below
                    report.gaps.append(f"solution at {_iso(source)} whose prediction is not in the recording")
                elif msg.accepted and report.restarts:
                    report.gaps.append(f"solution at {_iso(source)} whose prediction was lost in a restart")
                elif msg.accepted:
                    differ(source, "an accepted solution without a valid prediction")
                continue
            ours = controller.solve(problem)
            if bool(msg.accepted) != ours.accepted:
                if ours.accepted and msg.status in ("max_iter", "time_limit", "solver_error"):
                    # the recorded solver failed where a replay solves: the controller held, which is
                    # always allowed; shown, not failed
                    report.gaps.append(f"solver fallback at {_iso(source)} ({msg.reason}) where a replay solves")
                else:
                    differ(
                        source,
                        f"solution accepted={msg.accepted} ({msg.reason}), replay accepted={ours.accepted} ({ours.reason})",
                    )
            elif ours.accepted:
                recorded_u = np.asarray(msg.values, dtype=float)
                moves = np.abs(recorded_u - ours.values) / np.maximum(config.max_move_per_tick, 1e-12)
                recorded_objective = objective_value(
                    config, builder.gain @ recorded_u + problem.offset, recorded_u, problem.u_now
                )
                feasible = builder.verify(recorded_u, problem, builder.bounds(problem)) == ""
                # a different point is fine when it is feasible and as good: flat optima exist and
                # warm starts differ after a restart
                as_good = feasible and abs(recorded_objective - ours.objective) <= OBJECTIVE_TOL * max(
                    1.0, abs(ours.objective)
                )
                if moves.max() > SOLUTION_TOL_MOVES and not as_good:
                    j = int(np.argmax(moves))
                    differ(
                        source,
                        f"solution {catalog.controllables[j]}: recorded {msg.values[j]:.9g}, replay {ours.values[j]:.9g}",
                    )
                elif abs(msg.objective - recorded_objective) > OBJECTIVE_TOL * max(1.0, abs(recorded_objective)):
                    differ(
                        source,
                        f"objective recorded {msg.objective:.9g}, the recorded values give {recorded_objective:.9g}",
                    )
                series["objective"].append((source, float(msg.objective)))
        elif topic in (topics.DECISION, topics.SETPOINT):
            late.append((topic, msg, key(topic, _ns(msg.source_stamp))))

    incomplete = bool(report.restarts) or not report.complete
    gate = SetpointGate(catalog, config.max_move_per_tick, Mode.ON)
    last_mode: int | None = None
    for topic, msg, k in late:
        source = k[0]
        if topic == topics.DECISION:
            if last_mode is not None and msg.mode != last_mode:
                report.mode_changes.append(f"{_iso(source)}: {Mode(last_mode).name} -> {Mode(msg.mode).name}")
            last_mode = int(msg.mode)
            published = len(msg.values) > 0
            label = "published" if published else (msg.reason.split(":")[0] or "no reason")
            report.status_counts[label] = report.status_counts.get(label, 0) + 1
            if not published and not msg.reason:
                report.failures.append(f"tick {_iso(source)}: nothing published and no reason recorded")
            solution, answered = solutions.get(k), frames.get(k)
            if solution is None or answered is None:
                if published:
                    (report.gaps if incomplete else report.failures).append(
                        f"tick {_iso(source)}: a command whose solution or frame is not in the recording"
                    )
                continue
            gate.mode = Mode(msg.mode)
            expected = gate.decide(
                np.asarray(solution.values), bool(solution.accepted), solution.reason, source, source, answered[u_cols]
            )
            if expected.publish != published:
                what = f"decision published={published} ({msg.reason}), the gate on the recorded solution says {expected.publish} ({expected.reason})"
                if not published and incomplete:
                    report.gaps.append(
                        f"tick {_iso(source)}: {what}; a restarted node refuses until it has seen a frame"
                    )
                else:
                    differ(source, what)
        else:
            report.commands += 1
            _check_command(report, msg, source, frames.get(k), solutions.get(k), builder, catalog, incomplete)
            series["command_stamps"].append(source)
            series["commands"].append(np.asarray(msg.values, dtype=float))
    running = [v for v in frames.values() if usable_mask(v, catalog)[0]]
    report.kpis = plant_kpis(catalog, np.array(running)) if running else {}
    report.series = {"catalog": catalog, **series}


def _check_command(
    report: AuditReport,
    msg: Any,
    source: int,
    frame: np.ndarray | None,
    solution: Any,
    builder: Any,
    catalog: Catalog,
    incomplete: bool = False,
) -> None:
    """Every command: mode ON, catalog names, inside bounds always; with its frame, inside move
    limits and sums too, and equal to its solution. A command whose frame was lost in a crash is
    a gap (it cannot be fully checked), anywhere else a failure."""
    where = f"command at {_iso(source)}"
    values = np.asarray(msg.values, dtype=float)
    if msg.mode != Mode.ON:
        report.failures.append(f"{where}: published in mode {Mode(msg.mode).name}, only ON may command")
    if tuple(msg.names) != catalog.controllables or values.shape != (len(catalog.controllables),):
        report.failures.append(f"{where}: names or length differ from the catalog's controllables")
        return
    outside = np.flatnonzero(
        (values < catalog.controllable_lower - 1e-9) | (values > catalog.controllable_upper + 1e-9)
    )
    if outside.size:
        k = int(outside[0])
        report.failures.append(f"{where}: outside limits: {catalog.controllables[k]} = {values[k]:.6g} outside bounds")
    if frame is None:
        (report.gaps if incomplete else report.failures).append(f"{where}: answers no recorded frame")
        return
    # the limits depend on the frame alone (current values, the signals sums follow), not on the
    # prediction, so a command is checked in full even when its prediction is not in the recording
    problem = TickProblem(np.zeros(len(catalog.targets)), frame[catalog.columns(catalog.controllables)], frame)
    why = builder.verify(values, problem, builder.bounds(problem))
    if why and not outside.size:
        report.failures.append(f"{where}: outside limits: {why}")
    if solution is None or not np.array_equal(np.asarray(solution.values, dtype=float), values):
        report.failures.append(f"{where}: differs from the solution it answers")


def _iso(stamp_ns: int) -> str:
    from boiler_ctrl.io.historian_csv import iso_from_ns

    return iso_from_ns(stamp_ns)


# --- report -------------------------------------------------------------------------------------
def _png(fig: Any) -> str:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=90)
    return base64.b64encode(buffer.getvalue()).decode()


def figures(report: AuditReport) -> dict[str, str]:
    """Base64 PNGs: predicted against actual per zone, setpoints with bounds, objective per tick."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = report.series
    if not s or not s.get("stamps"):
        return {}
    catalog: Catalog = s["catalog"]
    out: dict[str, str] = {}
    t0 = s["stamps"][0]
    days = (np.array(s["stamps"]) - t0) / 86_400e9
    predicted, actual = np.array(s["predicted"]), np.array(s["actual"])
    n = len(catalog.targets)
    fig, axes = plt.subplots((n + 1) // 2, 2, figsize=(13, 2.2 * ((n + 1) // 2)), squeeze=False)
    for k, name in enumerate(catalog.targets):
        ax = axes[k // 2, k % 2]
        ax.plot(days, actual[:, k], lw=0.6, label="actual")
        ax.plot(days, predicted[:, k], lw=0.6, label="predicted (at applied controllables)")
        ax.set_title(name, fontsize=9)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    out["predicted_vs_actual"] = _png(fig)
    plt.close(fig)
    if s["commands"]:
        commands = np.array(s["commands"])
        cdays = (np.array(s["command_stamps"]) - t0) / 86_400e9
        groups = [g for g in catalog.groups.values() if g.role.value == "controllable"] or []
        fig, axes = plt.subplots(max(len(groups), 1), 1, figsize=(13, 3 * max(len(groups), 1)), squeeze=False)
        for r, group in enumerate(groups):
            ax = axes[r, 0]
            for name in group.members:
                k = catalog.controllables.index(name)
                ax.plot(cdays, commands[:, k], lw=0.6)
            first = catalog.signal(group.members[0])
            ax.axhline(first.lower, color="k", ls="--", lw=0.8)
            ax.axhline(first.upper, color="k", ls="--", lw=0.8)
            ax.set_title(f"{group.name}: commanded setpoints and bounds", fontsize=9)
            ax.set_ylabel(first.unit)
            ax.grid(alpha=0.3)
        fig.tight_layout()
        out["setpoints"] = _png(fig)
        plt.close(fig)
    if s["objective"]:
        obj = np.array(s["objective"])
        fig, ax = plt.subplots(figsize=(13, 3))
        ax.plot((obj[:, 0] - t0) / 86_400e9, obj[:, 1], lw=0.6)
        ax.set_title("objective per tick", fontsize=9)
        ax.set_xlabel("plant days")
        ax.grid(alpha=0.3)
        fig.tight_layout()
        out["objective"] = _png(fig)
        plt.close(fig)
    return out


def write_html(report: AuditReport, path: Path) -> None:
    doc = report.document()
    rows = "".join(
        f"<tr><th>{html.escape(k)}</th><td>{html.escape(json.dumps(v) if not isinstance(v, str) else v)}</td></tr>"
        for k, v in doc.items()
        if k not in ("failures", "gaps")
    )
    lists = "".join(
        f"<h2>{title} ({len(items)})</h2><ul>{''.join(f'<li>{html.escape(i)}</li>' for i in items[:200])}</ul>"
        for title, items in (
            ("Failures", report.failures),
            ("Gaps", report.gaps),
            ("Mode changes", report.mode_changes),
            ("Restarts", report.restarts),
        )
    )
    images = "".join(
        f'<h2>{html.escape(name)}</h2><img src="data:image/png;base64,{data}" style="max-width:100%">'
        for name, data in figures(report).items()
    )
    color = {"VERIFIED": "#2a7", "VERIFIED_WITH_GAPS": "#c80", "FAILED": "#c22"}[report.verdict]
    path.write_text(
        f"<!doctype html><html><head><meta charset='utf-8'><title>boiler_ctrl audit</title>"
        f"<style>body{{font-family:sans-serif;margin:2em}} th{{text-align:left;padding-right:1em}}</style></head><body>"
        f"<h1>Audit of {html.escape(report.run_dir)}: <span style='color:{color}'>{report.verdict}</span></h1>"
        f"<table>{rows}</table>{lists}{images}</body></html>",
        encoding="utf-8",
    )
