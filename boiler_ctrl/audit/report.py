"""The audit's report: what each step found, the verdict and exit status, the series for pictures."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from boiler_ctrl.core.history import iso_from_ns
from boiler_ctrl.core.model import LinearModelSet

PREDICTION_TOL = 1e-9  # relative, per value
SOLUTION_TOL_MOVES = 1e-6  # in units of each controllable's move limit
OBJECTIVE_ABS_TOL = 1e-6  # objective units: another point is as good as the optimum only this close
EXIT_VERIFIED, EXIT_GAPS, EXIT_FAILED = 0, 3, 4
FINDINGS_KEPT = 2_000  # of each kind, in words; the rest are counted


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


@dataclass
class AuditReport:
    run_dir: str
    ending: str = ""
    complete: bool = False
    failures: Findings = field(default_factory=Findings)
    gaps: Findings = field(default_factory=Findings)
    mode_changes: list[str] = field(default_factory=list)
    restarts: list[str] = field(default_factory=list)
    first_difference: str = ""
    ticks: int = 0
    commands: int = 0
    commands_outside_limits: int = 0  # commands outside bounds, move limits or sums of the frame they answer
    status_counts: dict[str, int] = field(default_factory=dict)
    kpis: dict[str, float] = field(default_factory=dict)
    plant_side: dict[str, Any] = field(default_factory=dict)
    signature: str = ""
    run_model: RunModel | None = None  # None when the identity or every decision is missing
    tolerances: dict[str, float] = field(
        default_factory=lambda: {
            "prediction_relative": PREDICTION_TOL,
            "solution_moves": SOLUTION_TOL_MOVES,
            "objective_absolute": OBJECTIVE_ABS_TOL,
        }
    )
    series: dict[str, Any] = field(default_factory=dict, repr=False)
    # findings a restart or a cut explains (gaps then, failures otherwise): decided at the end,
    # when the audit has read how the recording ends: (failure, gap, tick or None)
    pending: list[tuple[str, str, int | None]] = field(default_factory=list, repr=False)
    pending_more: int = 0  # pending findings beyond FINDINGS_KEPT: only counted

    @property
    def interrupted(self) -> bool:
        """A node restarted or the recording was cut: some ticks cannot be proven in full."""
        return bool(self.restarts) or not self.complete

    def unexplained(self, failure: str, gap: str = "", stamp_ns: int | None = None) -> None:
        """A finding that is a gap where nodes restarted or the recording was cut (``gap``, or
        ``failure`` again), and a failure otherwise (with ``stamp_ns``, a re-decision that
        differs). How the recording ends is known only once it is read: :meth:`settle`."""
        if len(self.pending) < FINDINGS_KEPT:
            self.pending.append((failure, gap or failure, stamp_ns))
        else:
            self.pending_more += 1

    def settle(self) -> None:
        """Decide every pending finding, now that the ending and the restarts are known."""
        interrupted = self.interrupted
        for failure, gap, stamp in self.pending:
            if interrupted:
                self.gaps.append(gap)
            elif stamp is not None:
                self.differ(stamp, failure)
            else:
                self.failures.append(failure)
        (self.gaps if interrupted else self.failures).more += self.pending_more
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
            "ticks": self.ticks,
            "commands": self.commands,
            "commands_outside_limits": self.commands_outside_limits,
            "ticks_per_status": self.status_counts,
            "kpis": self.kpis,
            "plant_side": self.plant_side,
            "signature": self.signature,
            "model_sha256": self.run_model.model_sha256 if self.run_model else "",
            "model_parent": self.run_model.parent_sha256 if self.run_model else "",
            "model_recordings": len(self.run_model.trained_from) if self.run_model else 0,
            "tolerances": self.tolerances,
        }
