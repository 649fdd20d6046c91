"""Step 6, completeness: where the frames the controller saw skip ticks."""

from __future__ import annotations

from collections.abc import Sequence

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.audit.ticks import Key, Tick
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns

GAP_TICKS = 1.5  # a step of more than this many ticks between frames is a gap


def frame_gaps(ticks: Sequence[Tick], tick_s: float) -> dict[Key, int]:
    """``{tick after a gap: stamp of the latest frame before it}``, over the frames the predictor saw."""
    gaps: dict[Key, int] = {}
    latest: int | None = None
    for tick in ticks:
        if not tick.seen_by_predictor:
            continue
        if latest is not None and tick.stamp_ns - latest > GAP_TICKS * tick_s * NS_PER_S:
            gaps[tick.key] = latest
        latest = tick.stamp_ns if latest is None else max(tick.stamp_ns, latest)
    return gaps


def check_completeness(report: AuditReport, gaps: dict[Key, int]) -> None:
    for (stamp, _), before in gaps.items():
        report.gaps.append(
            f"{(stamp - before) / NS_PER_S:.0f} s between frames at {iso_from_ns(before)} and {iso_from_ns(stamp)}"
        )
