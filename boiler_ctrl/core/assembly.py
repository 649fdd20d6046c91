"""Plant frames from DCS tags that arrive one at a time: one frame per DCS scan, never two scans mixed.

A DCS bridge publishes each tag on its own topic with no stamp of its own, so the bridge decides
which scan a value belongs to by when it arrives:

* **With a clock** (the DCS side publishes /clock, one edge per scan): a value belongs to the scan
  of the clock at its arrival. A value that arrives after its scan was emitted is late: it is kept
  as the tag's latest value (stale in the next frame unless the tag arrives again), never counted
  in a newer scan.
* **Without a clock**: a scan begins with its first tag and is stamped with that tag's arrival
  time; a tag arriving a second time means the next scan has begun.

A scan's frame is emitted as soon as every tag has arrived in it. A scan that ends incomplete (the
next clock edge, a repeated tag, or ``settle_s`` wall seconds after its first tag) is emitted with
the tags that did not arrive flagged STALE, with their age, holding their last value, or MISSING
(never received: NaN). No frame at all until every tag has been seen once, unless
``startup_timeout_s`` of plant time has passed since the first message; until then incomplete
scans are dropped.

Limits: the values carry no stamp, so a DCS that publishes a scan's tags after the next clock edge
(across topics, DDS keeps no order) makes them late: they show as stale, never as fresh.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from boiler_ctrl.core.history import NS_PER_S


class TagQuality(enum.IntEnum):
    """Numbers match ``PlantFrame.QUALITY_*``."""

    GOOD = 0
    STALE = 1
    BAD = 2
    MISSING = 3


@dataclass(frozen=True)
class AssembledFrame:
    """One scan. ``age_s`` is how old each value is at ``stamp_ns`` (0 when it arrived in this
    scan, NaN when its scan is unknown or it was never received)."""

    stamp_ns: int
    values: np.ndarray  # (tags,)
    quality: np.ndarray  # (tags,) uint8, TagQuality
    age_s: np.ndarray  # (tags,)
    reason: str  # why the scan ended: every tag arrived, the next scan began, ...

    @property
    def complete(self) -> bool:
        return bool(np.all(self.quality == TagQuality.GOOD))


class FrameAssembler:
    """Args:
    n_tags: how many tags make a frame (catalog order).
    use_clock: scans follow the /clock edges (sim time) rather than the tags' arrival.
    settle_s: wall seconds after a scan's first tag to wait for the rest.
    startup_timeout_s: plant seconds after the first message after which frames go out even
        though some tag was never received (flagged MISSING).
    """

    def __init__(self, n_tags: int, *, use_clock: bool, settle_s: float, startup_timeout_s: float) -> None:
        self.n_tags, self.use_clock = n_tags, use_clock
        self.settle_s, self.startup_timeout_ns = settle_s, round(startup_timeout_s * NS_PER_S)
        self.values = np.full(n_tags, np.nan)
        self.value_scan_ns = np.full(n_tags, -1, dtype=np.int64)  # stamp of the scan each value came in; -1 unknown
        self.seen = np.zeros(n_tags, dtype=bool)
        self.in_scan = np.zeros(n_tags, dtype=bool)
        self.scan_ns: int | None = None  # the open scan's stamp (None: no scan open)
        self.scan_started_wall_s = 0.0
        self.clock_ns: int | None = None
        self.last_emitted_ns: int | None = None
        self.first_message_ns: int | None = None
        self.dropped_at_startup = 0

    @property
    def current_scan_ns(self) -> int | None:
        """The newest scan the plant is known to be in (a command for an older one is late)."""
        known = [s for s in (self.clock_ns, self.scan_ns, self.last_emitted_ns) if s is not None]
        return max(known) if known else None

    def readback(self, columns: np.ndarray) -> AssembledFrame | None:
        """The tags at ``columns`` as the plant reports them now: stamped with the scan it is in,
        GOOD where the value came in that scan, else STALE (an older scan's) or MISSING; None
        before any scan."""
        current = self.current_scan_ns
        if current is None:
            return None
        seen = self.seen[columns]
        fresh = (self.value_scan_ns[columns] == current) & seen
        quality = np.where(fresh, TagQuality.GOOD, np.where(seen, TagQuality.STALE, TagQuality.MISSING))
        return AssembledFrame(
            current, self.values[columns].copy(), quality.astype(np.uint8), np.zeros(len(columns)), "read-back"
        )

    def on_clock(self, clock_ns: int, wall_s: float, *, jumped: bool = False) -> list[AssembledFrame]:
        """A /clock message. Only an edge (the clock moving forward) matters: it ends the open scan.
        ``jumped``: a jump of the clock confirmed as the DCS side's (``core.plant_clock``), an edge
        even if it goes backwards (a DCS side restarted at an earlier time)."""
        if not jumped and self.clock_ns is not None and clock_ns <= self.clock_ns:
            return []
        self._first_message(clock_ns)
        out = self._close("the next scan began (clock edge)", clock_ns) if self.scan_ns is not None else []
        self.clock_ns = clock_ns
        return out

    def on_tag(self, index: int, value: float, now_ns: int, wall_s: float) -> list[AssembledFrame]:
        """Tag ``index`` (catalog order) arrived with ``value`` at plant time ``now_ns``."""
        self._first_message(now_ns)
        out: list[AssembledFrame] = []
        if self.use_clock:
            if self.clock_ns is None or self.clock_ns == self.last_emitted_ns:
                # before the first clock edge, or after this scan went out: not part of a scan
                self._keep(index, value, -1 if self.clock_ns is None else self.clock_ns)
                return out
            stamp = self.clock_ns
        else:
            if self.in_scan[index]:
                out += self._close("the next scan began (a tag arrived again)", now_ns)
            stamp = now_ns if self.scan_ns is None else self.scan_ns
        if self.scan_ns is None:
            self.scan_ns, self.scan_started_wall_s = stamp, wall_s
        self._keep(index, value, stamp)
        self.in_scan[index] = True
        if self.in_scan.all():
            out += self._close("every tag arrived", now_ns)
        return out

    def on_timer(self, now_ns: int, wall_s: float) -> list[AssembledFrame]:
        if self.scan_ns is not None and wall_s - self.scan_started_wall_s >= self.settle_s:
            return self._close(f"settle time of {self.settle_s:g} s passed", now_ns)
        return []

    def _keep(self, index: int, value: float, scan_ns: int) -> None:
        self.values[index], self.value_scan_ns[index], self.seen[index] = value, scan_ns, True

    def _first_message(self, now_ns: int) -> None:
        # 0: sim time before the first /clock (a tag can race it): the start-up timeout is plant
        # time, and starts with the first edge
        if self.first_message_ns is None and now_ns > 0:
            self.first_message_ns = now_ns

    def _close(self, reason: str, now_ns: int) -> list[AssembledFrame]:
        """End the open scan; its frame, unless start-up still waits for a tag never received."""
        stamp, fresh = self.scan_ns, self.in_scan.copy()
        self.scan_ns = None
        self.in_scan[:] = False
        assert stamp is not None
        started = self.first_message_ns is not None and now_ns - self.first_message_ns >= self.startup_timeout_ns
        if not (self.seen.all() or started):
            self.dropped_at_startup += 1
            return []
        self.last_emitted_ns = stamp
        quality = np.where(fresh, TagQuality.GOOD, np.where(self.seen, TagQuality.STALE, TagQuality.MISSING))
        known = (self.value_scan_ns >= 0) & ~fresh
        age = np.where(fresh, 0.0, math.nan)
        age[known] = (stamp - self.value_scan_ns[known]) / NS_PER_S
        values = np.where(self.seen, self.values, math.nan)
        return [AssembledFrame(int(stamp), values, quality.astype(np.uint8), age, reason)]
