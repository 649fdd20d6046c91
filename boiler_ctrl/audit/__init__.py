"""``boiler-ctrl audit RUN_DIR``: prove every setpoint of a recording from the recording alone.

A pipeline of named steps, each in its own module:

1. ``scan``: every file of the run, every message decoded with the recording's own definitions
   (a crash-cut MCAP is read up to its last complete message, damage anywhere is a failure);
   restarts of the recorder and how the recording ended;
2. ``identity``: catalog, configuration and model from the attachments, each checked against what
   the running controller announced on /controller/run_info; ``signatures``: with the public key,
   the signed chain over every message;
3. and 4. ``replay``: the recorded frames through a fresh predictor (re-derive predictions), each
   recorded prediction through a fresh OSQP controller (re-solve);
5. ``commands``: every decision follows from its solution and mode; every command inside bounds,
   move limits and sums of the frame it answers, equal to its solution; ``plant_side``: what the
   plant applied (the next frame's read-back), no lag, no move over a limit;
6. ``completeness``: every message there once and in order (frame numbers, one prediction,
   solution and decision per frame, the heartbeat's count of commands, announced modes, the
   counts of ``metadata.yaml``); where the frames skip ticks;
7. ``report``: verdict, KPIs and the series for ``html``'s pictures.

Exit status: 0 verified, 3 verified with gaps (cut off, missing ticks, restarts), 4 failed.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from boiler_ctrl.audit.commands import CommandCheck
from boiler_ctrl.audit.completeness import check_completeness, frame_gaps
from boiler_ctrl.audit.html import write_html
from boiler_ctrl.audit.identity import announced_source, check_announcements, load_identity
from boiler_ctrl.audit.lineage import run_model_of
from boiler_ctrl.audit.plant_side import check_plant_side
from boiler_ctrl.audit.replay import Replay
from boiler_ctrl.audit.report import EXIT_FAILED, EXIT_GAPS, EXIT_VERIFIED, AuditReport
from boiler_ctrl.audit.scan import RecordedMessage, scan_recording
from boiler_ctrl.audit.signatures import check_signatures
from boiler_ctrl.audit.ticks import group_ticks
from boiler_ctrl.core import topics
from boiler_ctrl.core.features import usable_mask
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.core.kpis import kpi_definitions, plant_kpis
from boiler_ctrl.core.reasons import ReasonCode

__all__ = ["EXIT_FAILED", "EXIT_GAPS", "EXIT_VERIFIED", "AuditReport", "audit_run", "write_html"]


def not_forwarded(messages: Sequence[RecordedMessage]) -> set[int]:
    """Stamps of the frames whose command the DCS bridge recorded as not forwarded (its word on
    /controller/command_path: any code but FORWARDED)."""
    out = set()
    for m in messages:
        if m.topic == topics.COMMAND_PATH and m.msg.command_code not in (0, ReasonCode.FORWARDED):
            out.add(int(m.msg.command_stamp.sec) * NS_PER_S + int(m.msg.command_stamp.nanosec))
    return out


def audit_run(run_dir: Path, verify_key: Ed25519PublicKey | None = None) -> AuditReport:
    """Audit one recording (with ``verify_key``, its signatures too). Raises RecordingError only
    when there is no MCAP to read at all."""
    run_dir = Path(run_dir)
    report = AuditReport(run_dir=str(run_dir))
    recording = scan_recording(report, run_dir)
    check_signatures(report, recording, verify_key)
    setup = load_identity(report, recording.attachments)
    if setup is None:
        return report
    check_announcements(report, recording.messages, setup)
    ticks = group_ticks(recording.messages)
    report.run_model = run_model_of(run_dir, setup, ticks)
    gaps = frame_gaps(ticks, setup.catalog.tick_s)
    replay = Replay(report, setup, gaps)
    replay.run(ticks)
    commands = CommandCheck(report, setup, replay.builder, replay.frame_values, replay.identify_builder)
    commands.run(ticks)
    check_plant_side(report, ticks, setup, announced_source(recording.messages), not_forwarded(recording.messages))
    check_completeness(report, recording, ticks, gaps, run_dir)
    running = [v for v in replay.frame_values.values() if usable_mask(v, setup.catalog)[0]]
    report.kpis = plant_kpis(kpi_definitions(setup.catalog, setup.config), np.array(running)) if running else {}
    report.series = {"catalog": setup.catalog, **replay.series, **commands.series}
    return report
