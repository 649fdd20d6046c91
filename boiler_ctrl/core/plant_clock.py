"""The plant clock under sim time, taken only where the plant's frames agree with it.

Safety argument first. Under sim time every node's "now" is the last ``/clock`` message it got,
and anyone on the DDS domain can publish one (the Jazzy wheels have no DDS Security). A node that
took an edge ten days ahead would find every genuine frame ten days old: the predictor refuses
them as stale, the setpoint node sees no frames, the recorder logs its messages out of order; a
forger who goes on publishing keeps the controller from commanding as long as it likes, and
nothing would name it. So a node takes a clock edge only when it is near what it knows of the
plant's time: within ``max_lead_ns`` of the clock it runs on, or of the newest frame's stamp. Any
other edge is refused (the node says so, naming who publishes ``/clock``) and kept as pending
until the next edge is taken. It is confirmed by a frame stamped near it (a replay over a gap in
its history: the clock comes first, its frame right after) or by the next edge continuing from
it, forward and within the tolerance (a DCS side that restarted at another time: the DCS bridge
makes the frames from the clock, and has no other time to check it by). A forger interleaved
with the genuine clock is never confirmed, for each genuine edge clears what is pending; one that
confirms itself (two edges in a row) or forges frames as well is a second writer of ``/clock`` or
of the frames, which the setpoint node and the DCS bridge name and hold for.

Before the first frame every edge is taken, as a ROS time source does: there is nothing yet to
measure against. The tolerance is the frame's own (``inputs.max_age_s``, both ways): a clock
the frames may be that far from is a clock the guard lets through.

Pure: no ROS. ``nodes.common.follow_plant_clock`` puts it between a node and its ``/clock``.
"""

from __future__ import annotations

from dataclasses import dataclass

from boiler_ctrl.core.errors import ConfigError

__all__ = ["ClockGuard", "ClockRefusal"]


@dataclass(frozen=True)
class ClockRefusal:
    """A clock edge not taken: where it was, and how far from the clock the node runs on."""

    edge_ns: int
    from_clock_ns: int  # edge minus the node's clock (positive: ahead)


class ClockGuard:
    """Which ``/clock`` edges a node takes (see the module's safety argument)."""

    def __init__(self, max_lead_ns: int) -> None:
        if max_lead_ns <= 0:
            raise ConfigError(f"clock guard: max lead {max_lead_ns} ns must be above 0 (inputs.max_age_s)")
        self.max_lead_ns = max_lead_ns
        self.clock_ns: int | None = None  # the last edge taken
        self.frame_ns: int | None = None  # the newest frame's stamp, as it arrived
        self.pending_ns: int | None = None  # the last edge refused, until a frame confirms it or one is taken
        self.refused = 0

    def _near(self, a_ns: int, b_ns: int | None) -> bool:
        return b_ns is not None and abs(a_ns - b_ns) <= self.max_lead_ns

    def edge(self, edge_ns: int) -> ClockRefusal | None:
        """A ``/clock`` message: None when it is taken (the node's clock moves to it), else why not."""
        if (
            self.clock_ns is None
            or self.frame_ns is None
            or (self.pending_ns is not None and 0 < edge_ns - self.pending_ns <= self.max_lead_ns)
            or self._near(edge_ns, self.clock_ns)
            or self._near(edge_ns, self.frame_ns)
        ):
            self.clock_ns, self.pending_ns = edge_ns, None
            return None
        self.pending_ns = edge_ns
        self.refused += 1
        return ClockRefusal(edge_ns, edge_ns - self.clock_ns)

    def frame(self, stamp_ns: int) -> int | None:
        """A frame's stamp (before the node judges the frame against its clock): the pending edge
        it confirms, which the node's clock moves to now, or None."""
        self.frame_ns = stamp_ns
        if self.pending_ns is not None and self._near(stamp_ns, self.pending_ns):
            self.clock_ns, self.pending_ns = self.pending_ns, None
            return self.clock_ns
        return None
