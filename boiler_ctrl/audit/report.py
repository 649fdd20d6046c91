"""The audit's report: what each step found, the verdict and exit status, the series for pictures."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Any

from boiler_ctrl.core.history import iso_from_ns
from boiler_ctrl.core.model import LinearModelSet

PREDICTION_TOL = 1e-9  # relative, per value
SOLUTION_TOL_MOVES = 1e-6  # in units of each controllable's move limit
OBJECTIVE_ABS_TOL = 1e-6  # objective units: another point is as good as the optimum only this close
EXIT_VERIFIED, EXIT_GAPS, EXIT_FAILED = 0, 3, 4
FINDINGS_KEPT = 2_000  # of each kind, in words; the rest are counted
# a finding this many ticks or fewer before or after where the graph was disrupted (a node
# restarted, the recording lost messages, it ends cut) may be the disruption's: the messages in
# flight as it went down, and those of a restarted node matching its peers anew
REACH_BEFORE_TICKS, REACH_AFTER_TICKS = 1, 3


class Node(enum.Enum):
    """Whose disruption a lost message can be: the recorder (a crash, a write failure, a late
    start, a cut end) loses any; a restarted node loses what it publishes and what its peers
    matching it anew miss of it."""

    RECORDER = "recorder"
    SOURCE = "frame source"
    PREDICTOR = "predictor"
    OPTIMIZER = "optimizer"
    SETPOINT = "setpoint"
    START = "the graph's start"  # every node matching its peers: timing for a few ticks, no loss after the first


# what each tick message's loss can be, besides the recorder's
LOST_FRAME = frozenset({Node.RECORDER, Node.SOURCE})
LOST_PREDICTION = frozenset({Node.RECORDER, Node.PREDICTOR})
LOST_SOLUTION = frozenset({Node.RECORDER, Node.OPTIMIZER})
LOST_DECISION = frozenset({Node.RECORDER, Node.SETPOINT})
# what is timing, not a lost message (a hold where the gate would publish, a command that missed
# its DCS scan): any node's restart, and the graph's start, move when messages arrive
ANY_NODE = frozenset(Node)


class Findings(list[str]):
    """A report's list of findings: the first :data:`FINDINGS_KEPT` in words, the rest counted
    (a recording altered on every tick must not need memory for every sentence)."""

    def __init__(self) -> None:
        super().__init__()
        self.more = 0

    def append(self, item: str) -> None:
        if len(self) < FINDINGS_KEPT:
            super().append(item)
        else:
            self.more += 1

    @property
    def total(self) -> int:
        return len(self) + self.more


def verdict_of(failed: bool, gaps: bool) -> str:
    return "FAILED" if failed else ("VERIFIED_WITH_GAPS" if gaps else "VERIFIED")


def exit_code_of(verdict: str) -> int:
    return {"VERIFIED": EXIT_VERIFIED, "VERIFIED_WITH_GAPS": EXIT_GAPS}.get(verdict, EXIT_FAILED)


@dataclass(frozen=True)
class RunModel:
    """One recording and the model it ran: what the lineage across recordings needs of it."""

    run_dir: str
    model_sha256: str
    first_decision_ns: int
    last_decision_ns: int
    commands: int  # 0: the model only advised (modes OFF, ADVISORY)
    file_hashes: frozenset[str]
    parent_sha256: str  # "" when the model names none
    trained_from: tuple[dict[str, Any], ...]
    model: LinearModelSet | None = None  # the model in force (the lineage re-derives its region from it)


@dataclass(frozen=True)
class Pending:
    """A finding a disruption near it explains (then ``gap``), a failure otherwise (a re-decision
    that differs, when ``difference``)."""

    failure: str
    gap: str
    stamp_ns: int  # the frame the finding is about
    difference: bool
    by: frozenset[Node]  # whose disruption may explain it


@dataclass
class AuditReport:
    run_dir: str
    ending: str = ""
    complete: bool = False
    failures: Findings = field(default_factory=Findings)
    gaps: Findings = field(default_factory=Findings)
    mode_changes: list[str] = field(default_factory=list)
    restarts: list[str] = field(default_factory=list)
    forgeries: Findings = field(default_factory=Findings)  # recorded links the controller did not sign (refused)
    first_difference: str = ""
    ticks: int = 0
    commands: int = 0
    commands_outside_limits: int = 0  # commands outside bounds, move limits or sums of the frame they answer
    status_counts: dict[str, int] = field(default_factory=dict)
    kpis: dict[str, float] = field(default_factory=dict)
    plant_side: dict[str, Any] = field(default_factory=dict)
    signature: str = ""
    links: str = ""  # whether the predictions and solutions were signed (audit.links)
    run_model: RunModel | None = None  # None when the identity or every decision is missing
    tolerances: dict[str, float] = field(
        default_factory=lambda: {
            "prediction_relative": PREDICTION_TOL,
            "solution_moves": SOLUTION_TOL_MOVES,
            "objective_absolute": OBJECTIVE_ABS_TOL,
        }
    )
    series: dict[str, Any] = field(default_factory=dict, repr=False)
    # findings a disruption near them explains (gaps then, failures otherwise): decided at the
    # end, when the audit has read every restart and how the recording ends
    pending: list[Pending] = field(default_factory=list, repr=False)
    pending_more: int = 0  # pending findings beyond FINDINGS_KEPT: only counted
    tick_ns: float = 0.0  # the catalog's tick: how far a disruption reaches
    # plant time (ns) from the last frame before each disruption to the first after it, whose, and
    # how many ticks after it it reaches
    disruptions: list[tuple[int, int, Node, int]] = field(default_factory=list, repr=False)
    last_tick_ns: int | None = None  # the latest frame the audit saw (a cut ending reaches back from it)
    cut_files: set[int] = field(default_factory=set, repr=False)  # files of the run a crash or a write failure cut

    @property
    def interrupted(self) -> bool:
        """A node restarted or the recording was cut: some ticks cannot be proven in full."""
        return bool(self.restarts) or not self.complete

    def restarted(self, what: str, node: Node, before_ns: int | None, after_ns: int) -> None:
        """``node`` restarted between the frames of ``before_ns`` (its last tick before, None when
        unknown) and ``after_ns`` (the first after)."""
        self.restarts.append(what)
        self.disrupted(node, before_ns, after_ns)

    def disrupted(
        self, node: Node, before_ns: int | None, after_ns: int, reach_after_ticks: int = REACH_AFTER_TICKS
    ) -> None:
        """``node``'s messages may be lost between these frames (a restart, a recorder that lost
        its tick) and ``reach_after_ticks`` after them."""
        self.disruptions.append((after_ns if before_ns is None else before_ns, after_ns, node, reach_after_ticks))

    def explained(self, stamp_ns: int, by: frozenset[Node]) -> bool:
        """A disruption of one of ``by`` reaches the frame of ``stamp_ns``: from
        :data:`REACH_BEFORE_TICKS` before it to :data:`REACH_AFTER_TICKS` after it, or the end of a
        recording that was cut (the recorder's). Anywhere else, or by another node, nothing
        explains a lost or late message, however often the graph restarted."""
        before_ns = REACH_BEFORE_TICKS * self.tick_ns
        cut_end = not self.complete and self.last_tick_ns is not None and stamp_ns >= self.last_tick_ns - before_ns
        if cut_end and Node.RECORDER in by:
            return True
        return any(
            node in by and start - before_ns <= stamp_ns <= end + reach * self.tick_ns
            for start, end, node, reach in self.disruptions
        )

    def unexplained(
        self, failure: str, stamp_ns: int, by: frozenset[Node], gap: str = "", difference: bool = False
    ) -> None:
        """A finding about the frame of ``stamp_ns`` that a disruption of one of ``by`` near it
        explains (``gap``, or ``failure`` again), and that is a failure otherwise (with
        ``difference``, a re-decision that differs). Restarts later in the recording may be near
        it: :meth:`settle`."""
        if len(self.pending) < FINDINGS_KEPT:
            self.pending.append(Pending(failure, gap or failure, stamp_ns, difference, by))
        else:
            self.pending_more += 1

    def settle(self) -> None:
        """Decide every pending finding, now that the ending and the restarts are known."""
        for finding in self.pending:
            if self.explained(finding.stamp_ns, finding.by):
                self.gaps.append(finding.gap)
            elif finding.difference:
                self.differ(finding.stamp_ns, finding.failure)
            else:
                self.failures.append(finding.failure)
        (self.gaps if self.interrupted else self.failures).more += self.pending_more  # beyond the words: counted
        self.pending, self.pending_more = [], 0

    def differ(self, stamp_ns: int, what: str) -> None:
        """The re-decision disagrees with the recording at this tick (the first one is kept apart)."""
        if not self.first_difference:
            self.first_difference = f"tick {iso_from_ns(stamp_ns)}: {what}"
        self.failures.append(f"re-decision differs at {iso_from_ns(stamp_ns)}: {what}")

    @property
    def verdict(self) -> str:
        return verdict_of(bool(self.failures), bool(self.gaps or self.restarts or not self.complete))

    @property
    def exit_code(self) -> int:
        return exit_code_of(self.verdict)

    def document(self) -> dict[str, Any]:
        return {
            "run_dir": self.run_dir,
            "verdict": self.verdict,
            "exit_code": self.exit_code,
            "recording_ending": self.ending,
            "recording_complete": self.complete,
            "failures": self.failures,
            "failures_not_listed": self.failures.more,
            "gaps_not_listed": self.gaps.more,
            "first_difference": self.first_difference,
            "gaps": self.gaps,
            "mode_changes": self.mode_changes,
            "restarts": self.restarts,
            "forgeries": self.forgeries,
            "forgeries_not_listed": self.forgeries.more,
            "ticks": self.ticks,
            "commands": self.commands,
            "commands_outside_limits": self.commands_outside_limits,
            "ticks_per_status": self.status_counts,
            "kpis": self.kpis,
            "plant_side": self.plant_side,
            "signature": self.signature,
            "links": self.links,
            "model_sha256": self.run_model.model_sha256 if self.run_model else "",
            "model_parent": self.run_model.parent_sha256 if self.run_model else "",
            "model_recordings": len(self.run_model.trained_from) if self.run_model else 0,
            "tolerances": self.tolerances,
        }
