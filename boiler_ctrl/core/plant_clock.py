"""The plant clock under sim time, taken only where the plant's frames agree with it.

Safety argument first. Under sim time every node's "now" is the last ``/clock`` message it got,
and anyone on the DDS domain can publish one (the Jazzy wheels have no DDS Security). A node that
took an edge ten days ahead would find every genuine frame ten days old: the predictor refuses
them as stale, the setpoint node sees no frames, the recorder logs its messages out of order; a
forger who goes on publishing keeps the controller from commanding as long as it likes, and
nothing would name it. So a node takes a clock edge only when it is near what it knows of the
plant's time: within ``max_lead_ns`` of the newest frame's stamp (an edge comes a scan ahead of
its frame, so three scans' tolerance is room enough; not of the clock itself, which steps each
a little ahead would walk as far as anyone likes), and no more than ``MAX_STEP_SCANS`` scans
after the edge taken before it, never behind it. A plant's clock moves on by a scan (or less)
per edge and never goes back; a forger who sent one edge per scan, each just inside the
tolerance ahead of the frames, made the DCS bridge open its scans at the forged times (nothing
commanded while it went on, and nothing said: every edge was "near"); two writers interleaved
show as a clock that goes back, which is now refused and said. Any
other edge is refused (the node says so, naming who publishes ``/clock``) and kept as pending
until an edge near the frames is taken. It is confirmed by a frame stamped near it (a replay over
a gap in its history: the clock comes first, its frame right after), or by a run of
``CONFIRM_EDGES`` edges each continuing the one before (forward, by at most the step), over at
least ``CONFIRM_WALL_S`` of wall time (a DCS side that restarted at another time: the DCS bridge
makes the frames from the clock and has nothing else to check it by). A DCS side under sim time
runs faster than real time, so a genuine clock still there sends an edge near the frames within
those seconds, which clears what is pending: a forger interleaved with the genuine clock
is never confirmed, however fast it sends. One that forges a frame as well, or goes on while the
genuine clock is silent, is a second writer of ``/clock`` or of the frames, which the setpoint
node and the DCS bridge name and hold for (unless it takes the source's own name: a restart's
lingering predecessor looks the same).

Before the first frame every edge is taken, as a ROS time source does: there is nothing yet to
measure against. The tolerance is the frame's own (``inputs.max_age_s``, both ways): a clock
the frames may be that far from is a clock the guard lets through.

Pure: no ROS. ``nodes.common.follow_plant_clock`` puts it between a node and its ``/clock``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from boiler_ctrl.core.errors import ConfigError

if TYPE_CHECKING:
    from boiler_ctrl.core.setup import ControllerSetup

__all__ = ["ClockGuard", "ClockRefusal"]


@dataclass(frozen=True)
class ClockRefusal:
    """A clock edge not taken: where it was, and how far from the clock the node runs on."""

    edge_ns: int
    from_clock_ns: int  # edge minus the node's clock (positive: ahead)


MAX_STEP_SCANS = 1.5  # an edge further than this after the last one taken is not the next scan
CONFIRM_EDGES = 3  # edges of a jump, each continuing the one before, before the jump is taken
CONFIRM_WALL_S = 2.0  # wall seconds they must span, with no edge near the frames among them


@dataclass
class _Pending:
    """Edges far from what the node knows, each continuing the one before (a jump's beginning)."""

    first_wall_s: float
    last_ns: int
    edges: int = 1


class ClockGuard:
    """Which ``/clock`` edges a node takes (see the module's safety argument)."""

    @classmethod
    def of(cls, setup: ControllerSetup) -> ClockGuard:
        """The guard every node runs: a frame's own tolerance (``inputs.max_age_s``) and the
        catalog's scan (``tick_s``)."""
        return cls(round(setup.config.inputs.max_age_s * 1e9), round(setup.catalog.tick_s * 1e9))

    def __init__(self, max_lead_ns: int, scan_ns: int) -> None:
        if max_lead_ns <= 0:
            raise ConfigError(f"clock guard: max lead {max_lead_ns} ns must be above 0 (inputs.max_age_s)")
        if scan_ns <= 0:
            raise ConfigError(f"clock guard: scan {scan_ns} ns must be above 0 (the catalog's tick_s)")
        self.max_lead_ns = max_lead_ns
        self.max_step_ns = round(MAX_STEP_SCANS * scan_ns)
        self.clock_ns: int | None = None  # the last edge taken
        # the plant's time as the node knows it: the newest frame's stamp (as it arrived), or the
        # edge of a jump confirmed by the clock itself until a frame comes
        self.frame_ns: int | None = None
        self.pending: _Pending | None = None  # refused edges, until confirmed or an edge near the frames is taken
        self.jumped = False  # the last edge taken moved the clock further than the tolerance
        self.refused = 0

    @property
    def pending_ns(self) -> int | None:
        """The last edge refused and still pending."""
        return None if self.pending is None else self.pending.last_ns

    def _near(self, a_ns: int, b_ns: int | None) -> bool:
        return b_ns is not None and abs(a_ns - b_ns) <= self.max_lead_ns

    def _take(self, edge_ns: int, *, jumped: bool) -> None:
        self.clock_ns, self.pending, self.jumped = edge_ns, None, jumped

    def edge(self, edge_ns: int, wall_s: float) -> ClockRefusal | None:
        """A ``/clock`` message (``wall_s``: monotonic seconds when it came): None when it is
        taken (the node's clock moves to it), else why not."""
        # near the frames, not near the clock: near the clock, edges each a little ahead would walk
        # it as far as anyone likes (a reviewer's ladder: ten edges 1,200 s apart, 3 ms apart)
        if self.clock_ns is None or self.frame_ns is None:
            self._take(edge_ns, jumped=self.clock_ns is not None and not self._near(edge_ns, self.clock_ns))
            return None
        # the next scan: not behind the clock, at most a step past what the node knows (the clock,
        # or a frame that came before its edge)
        latest_ns = max(self.clock_ns, self.frame_ns)
        if self._near(edge_ns, self.frame_ns) and self.clock_ns <= edge_ns <= latest_ns + self.max_step_ns:
            self._take(edge_ns, jumped=not self._near(edge_ns, self.clock_ns))
            return None
        run = self.pending
        if run is not None and 0 < edge_ns - run.last_ns <= self.max_step_ns:
            run.last_ns, run.edges = edge_ns, run.edges + 1
            if run.edges >= CONFIRM_EDGES and wall_s - run.first_wall_s >= CONFIRM_WALL_S:
                self._take(edge_ns, jumped=True)
                self.frame_ns = edge_ns  # the plant's time now, until its first frame
                return None
        else:
            self.pending = _Pending(wall_s, edge_ns)
        self.refused += 1
        return ClockRefusal(edge_ns, edge_ns - self.clock_ns)

    def frame(self, stamp_ns: int) -> int | None:
        """A frame's stamp (before the node judges the frame against its clock): the pending edge
        it confirms, which the node's clock moves to now, or None."""
        self.frame_ns = stamp_ns
        pending = self.pending_ns
        if pending is not None and self._near(stamp_ns, pending):
            self._take(pending, jumped=True)
            return pending
        return None
