"""``boiler-ctrl audit RUN_DIR``: prove every setpoint of a recording from the recording alone.

One pass over the recording's files, record by record, in bounded memory: each message goes to
the steps that look at messages as it is read, and each tick, once its messages are together
(``ticks``), to the steps that look at ticks. The steps, each in its own module:

1. ``scan``: every file of the run, every message decoded with the recording's own definitions
   (a crash-cut MCAP is read up to its last complete message, damage anywhere is a failure);
   restarts of the recorder and how the recording ended;
2. ``identity``: catalog, configuration and model from the attachments, each checked against what
   the running controller announced on /controller/run_info; ``signatures``: with the public key,
   the signed chain over every message; ``links``: every prediction and solution signed with the
   key the predictor announced (a forger's is named and kept out of the ticks);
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

from pathlib import Path

from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey

from boiler_ctrl.audit.commands import CommandCheck
from boiler_ctrl.audit.completeness import Completeness, FrameGap, FrameGaps
from boiler_ctrl.audit.html import write_html
from boiler_ctrl.audit.identity import Announcements, check_continuation, load_identity
from boiler_ctrl.audit.lineage import DecisionSpan
from boiler_ctrl.audit.links import LinkCheck
from boiler_ctrl.audit.plant_side import PlantSide
from boiler_ctrl.audit.replay import PredictorStates, Replay
from boiler_ctrl.audit.report import EXIT_FAILED, EXIT_GAPS, EXIT_VERIFIED, REACH_AFTER_TICKS, AuditReport, Node
from boiler_ctrl.audit.scan import (
    Attachment,
    FileEnd,
    FileStart,
    RecordedMessage,
    RecordingScan,
    Signature,
    Undecodable,
)
from boiler_ctrl.audit.series import KpiFrames
from boiler_ctrl.audit.signatures import SignatureCheck
from boiler_ctrl.audit.ticks import Tick, TickWindow
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.core.kpis import kpi_definitions
from boiler_ctrl.core.setup import ControllerSetup

__all__ = ["EXIT_FAILED", "EXIT_GAPS", "EXIT_VERIFIED", "AuditReport", "audit_run", "write_html"]


class _Steps:
    """The steps that follow the identity, fed one tick at a time."""

    def __init__(self, report: AuditReport, setup: ControllerSetup) -> None:
        self.report, self.setup = report, setup
        report.tick_ns = setup.catalog.tick_s * NS_PER_S
        self.latest: Tick | None = None  # the latest tick with a frame, in the order ticks are handed on
        self.predictors = PredictorStates()
        self.announcements = Announcements(report, setup, self.predictors)
        self.gaps = FrameGaps(setup.catalog.tick_s, report.cut_files)
        self.replay = Replay(report, setup, self.predictors)
        self.commands = CommandCheck(report, setup, self.replay.builder, self.replay.identify_builder)
        self.plant = PlantSide(setup)
        self.completeness = Completeness(report)
        self.span = DecisionSpan()
        self.kpis = KpiFrames(kpi_definitions(setup.catalog, setup.config))
        self.window = TickWindow()
        self.links = LinkCheck(report)

    def message(self, m: RecordedMessage, file_name: str) -> None:
        self.completeness.message(m, file_name)  # what the recording holds, a forger's messages too
        if not self.links.message(m):
            return  # a forger's prediction or solution: named, and no tick's
        self.announcements.message(m)
        self.plant.message(m)
        for tick in self.window.add(m):
            self.tick(tick)

    def tick(self, tick: Tick) -> None:
        gap = self.gaps.before(tick)
        self._disruption(tick, gap)
        values, running = self.replay.tick(tick, gap)
        self.commands.tick(tick, values)
        self.plant.tick(tick)
        self.completeness.tick(tick, gap)
        self.span.tick(tick)
        if values is not None and running:
            self.kpis.add(values)

    def _disruption(self, tick: Tick, gap: FrameGap | None) -> None:
        """Where messages may be lost: the recording's first tick (every node matching its peers
        for the first time), where the recorder went on in another file after a crash or a write
        failure cut the one before (its restart is named where the file ends; a file closed
        properly loses nothing), or where the predictor saw frames the recording lacks."""
        latest, report = self.latest, self.report
        if report.last_tick_ns is None:
            # a message lost at the first tick alone (a forger deletes no first commands); timing
            # for the usual reach
            for node in Node:
                report.disrupted(
                    node, None, tick.stamp_ns, reach_after_ticks=REACH_AFTER_TICKS if node is Node.START else 0
                )
        report.last_tick_ns = tick.stamp_ns if report.last_tick_ns is None else max(report.last_tick_ns, tick.stamp_ns)
        if tick.frame is None:
            return
        after_cut = (
            latest is not None and tick.frame_file != latest.frame_file and latest.frame_file in report.cut_files
        )
        if after_cut or (gap and gap.unseen):
            report.disrupted(Node.RECORDER, latest.stamp_ns if latest is not None else None, tick.stamp_ns)
        self.latest = tick

    def finish(self, scan: RecordingScan, run_dir: Path) -> None:
        for tick in self.window.drain():
            self.tick(tick)
        self.links.finish()
        self.replay.finish()
        report = self.report
        self.announcements.finish()
        self.plant.finish(report, self.announcements.source)
        self.completeness.finish(scan.undecoded, run_dir)
        report.run_model = self.span.run_model(run_dir, self.setup, scan.file_hashes)
        report.kpis = self.kpis.values()
        report.series = {"catalog": self.setup.catalog, **self.replay.series, **self.commands.series}


def audit_run(run_dir: Path, verify_key: Ed25519PublicKey | None = None) -> AuditReport:
    """Audit one recording (with ``verify_key``, its signatures too), in one pass over its files
    and in bounded memory. Raises RecordingError only when there is no MCAP to read at all."""
    run_dir = Path(run_dir)
    report = AuditReport(run_dir=str(run_dir))
    scan = RecordingScan(report, run_dir)
    signatures = SignatureCheck(report, verify_key)
    steps: _Steps | None = None
    identified = False  # the identity was looked at (at the first message, or the end)
    file_name = ""
    file_attachments: dict[str, bytes] = {}
    for event in scan:
        if isinstance(event, FileStart):
            signatures.start()
            file_name, file_attachments = event.name, {}
        elif isinstance(event, Attachment):
            signatures.attachment(event.name, event.data)
            file_attachments[event.name] = event.data
        elif isinstance(event, Signature):
            signatures.metadata(event.record)
        elif isinstance(event, Undecodable):
            signatures.message(event.raw)
        elif isinstance(event, RecordedMessage):
            signatures.message(event.raw)
            if not identified:
                identified = True
                setup = load_identity(report, scan.attachments)
                steps = _Steps(report, setup) if setup is not None else None
            if steps is not None:
                steps.message(event, file_name)
        elif isinstance(event, FileEnd):
            signatures.end(event.file)
            if event.index > 0 and file_attachments:
                check_continuation(report, file_name, file_attachments, scan.attachments)
    if not identified:
        load_identity(report, scan.attachments)  # a recording without a message: its identity still counts
    if steps is not None:
        steps.finish(scan, run_dir)
    report.settle()
    return report
