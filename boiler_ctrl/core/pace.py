"""Whether a paced source gives the graph time to decide: a frame is decided late when its
decision comes after the next frame went out (``tick_s / speed`` wall seconds later); in closed
loop the plant then applies it a tick late, which the audit finds.

What can be said honestly, and when: before the first ticks nothing (the decision latency of
this graph on this machine is not known until measured). The first ``WARM_UP_TICKS`` decisions
carry start-up costs (the first solves, the graph's discovery) and say nothing about the pace;
after them, a frame decided late is a fact as soon as it happens, and the p99 of the latencies
stands for the graph's once ``MIN_SAMPLE`` of them are measured (said with the speed it allows).
The pace is too fast as soon as a frame after the warm-up was decided late.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

WARM_UP_TICKS = 5  # the first decisions include the first solves and the graph's discovery
MIN_SAMPLE = 20  # decisions after the warm-up before their p99 stands for the graph's latency


@dataclass(frozen=True)
class Pace:
    tick_wall_s: float  # wall seconds between frames (tick_s / speed); 0: lockstep
    speed: float
    decided: int  # frames after the warm-up whose decision was measured
    late: int  # of those, decided more than a tick's wall time after they went out (the next one was out)
    latency_p99_s: float | None  # after the warm-up; None: too few decisions measured yet

    @property
    def too_fast(self) -> bool:
        """A frame after the warm-up was decided late (its latency was longer than a tick's wall
        time); lockstep never is (the next frame waits for the decision)."""
        return self.tick_wall_s > 0 and self.late > 0

    @property
    def fastest_speed(self) -> float | None:
        """The speed whose tick is the measured p99 latency: faster than this, frames are decided late."""
        if self.latency_p99_s is None or self.latency_p99_s <= 0:
            return None
        return self.speed * self.tick_wall_s / self.latency_p99_s

    def describe(self) -> str:
        """The pace in words: the tick's wall time, the frames decided late, the latency measured."""
        text = (
            f"a tick is {self.tick_wall_s * 1e3:.1f} ms of wall time at --speed {self.speed:g}; after the first "
            f"{WARM_UP_TICKS} ticks, {self.late} of {self.decided} frames were decided after the next one went out"
        )
        if self.latency_p99_s is not None:
            text += f", decision latency p99 {self.latency_p99_s * 1e3:.1f} ms"
        fastest = self.fastest_speed
        if self.too_fast and fastest is not None:
            text += f" (at that latency a tick needs --speed {fastest:.0f} or less)"
        return text


def pace_of(tick_wall_s: float, speed: float, latencies_s: Sequence[float]) -> Pace:
    """The pace of a run so far, from each measured frame-to-decision latency (wall seconds)."""
    steady = np.asarray(latencies_s, dtype=float)[WARM_UP_TICKS:]
    late = int(np.count_nonzero(steady > tick_wall_s)) if tick_wall_s > 0 else 0
    p99 = float(np.percentile(steady, 99)) if steady.size >= MIN_SAMPLE else None
    return Pace(tick_wall_s, speed, int(steady.size), late, p99)
