"""What the setpoint node observes around the ticks, as HOLD causes with their reason codes.

The gate (``core.gate``) holds while any cause is in force. Each cause comes from one watch, and
each watch is pure logic fed by the node with what it saw and when (no clock is read here):

* :class:`FrameWatch`: frames (and solutions) arriving; how long each has been silent, counted
  from the last one or from the start, never from time 0;
* :class:`PlantFollowWatch`: the plant's read-back against the command it should hold;
* the graph's other participants (``core.participants``), the recorder's state and the DCS
  bridge's word on the command path, which the node turns into causes directly.

:class:`HealthBoard` keeps the latest word of each watch and makes the :class:`Health` record the
gate follows.
"""

from __future__ import annotations

import itertools
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from boiler_ctrl.core.history import NS_PER_S, iso_from_ns
from boiler_ctrl.core.reasons import ReasonCode, reason_text
from boiler_ctrl.core.setup import ControllerSetup

WATCHDOG_TICKS = 2  # no solution for this many ticks: the setpoint node says so (ERROR)
NO_FRAME_TICKS = 2  # no frame for this many ticks of plant time: HOLD


@dataclass(frozen=True)
class HoldCause:
    """Why the controller holds: a reason code and the detail (which topic, node, signal)."""

    code: ReasonCode
    detail: str = ""

    @property
    def text(self) -> str:
        return reason_text(self.code, self.detail)


@dataclass(frozen=True)
class Health:
    """The causes in force now (empty: nothing around the ticks holds the controller)."""

    causes: tuple[HoldCause, ...] = ()

    @property
    def ok(self) -> bool:
        return not self.causes


class HealthBoard:
    """The latest word of each watch (by name); :attr:`health` is what the gate follows."""

    def __init__(self) -> None:
        self._causes: dict[str, HoldCause] = {}

    def report(self, watch: str, cause: HoldCause | None) -> bool:
        """Set (or clear, with None) ``watch``'s cause; True when that changed anything."""
        if self._causes.get(watch) == cause:
            return False
        if cause is None:
            del self._causes[watch]
        else:
            self._causes[watch] = cause
        return True

    def cause(self, watch: str) -> HoldCause | None:
        return self._causes.get(watch)

    @property
    def health(self) -> Health:
        # two watches can find one thing (the bridge's word and the node's own look at a topic)
        return Health(tuple(dict.fromkeys(self._causes[w] for w in sorted(self._causes))))


def watchdog_s(configured_s: float, tick_s: float) -> float:
    """The setpoint's watchdog: as configured, or (0) :data:`WATCHDOG_TICKS` of the catalog's tick."""
    return configured_s if configured_s > 0 else WATCHDOG_TICKS * tick_s


@dataclass(frozen=True)
class Silence:
    """How long frames and solutions have been silent (seconds), measured from the last one or
    from the start on the plant clock, and on the wall clock."""

    frames_s: float
    solutions_s: float
    frames_wall_s: float
    frames_seen: int


class FrameWatch:
    """Frames and solutions arriving, against two clocks: the node's ROS clock (the plant's, under
    sim time) and the wall clock.

    No frame for :data:`NO_FRAME_TICKS` ticks of the ROS clock, since the last frame or since the
    start, is "no frames". Under sim time the ROS clock runs only while something publishes the
    plant's clock, so there the wall clock is watched too: before the first frame, ``frames_wait_s``
    wall seconds without one (a namespace or tag map that points nowhere); after, twice the
    longest wall interval between recent frames (at least ``frames_wait_s``), since the DCS side's
    pace is whatever it is.

    Args:
        tick_s: the plant's tick.
        sim_time: the node follows /clock (its ROS clock stands still without one).
        frames_wait_s: wall seconds (see above).
    """

    RECENT = 10  # frames whose wall intervals set the pace

    def __init__(self, tick_s: float, sim_time: bool, frames_wait_s: float) -> None:
        self.tick_ns = round(tick_s * NS_PER_S)
        self.sim_time, self.wait_ns = sim_time, round(frames_wait_s * NS_PER_S)
        self.start_ros_ns: int | None = None  # the first reading of a running ROS clock
        self.start_wall_ns: int | None = None
        self.last_frame: tuple[int | None, int] | None = None  # (ROS ns or None: clock not running, wall ns)
        self.last_solution_ros_ns: int | None = None
        self.frame_walls: deque[int] = deque(maxlen=self.RECENT + 1)
        self.frames = 0

    def start(self, ros_ns: int, wall_ns: int) -> None:
        """The node began watching (activation)."""
        self.start_wall_ns = wall_ns
        self.start_ros_ns = ros_ns if ros_ns > 0 else None
        self.last_frame, self.last_solution_ros_ns, self.frames = None, None, 0
        self.frame_walls.clear()

    def _clock(self, ros_ns: int) -> int | None:
        """``ros_ns`` when the ROS clock runs (None: sim time before any /clock); notes its start."""
        if ros_ns <= 0:
            return None
        if self.start_ros_ns is None:
            self.start_ros_ns = ros_ns
        return ros_ns

    def frame(self, ros_ns: int, wall_ns: int) -> None:
        self.last_frame = (self._clock(ros_ns), wall_ns)
        self.frame_walls.append(wall_ns)
        self.frames += 1

    def solution(self, ros_ns: int) -> None:
        self.last_solution_ros_ns = self._clock(ros_ns)

    def silence(self, ros_ns: int, wall_ns: int) -> Silence:
        now = self._clock(ros_ns)
        start_wall = self.start_wall_ns if self.start_wall_ns is not None else wall_ns

        def since(last: int | None) -> float:
            reference = last if last is not None else self.start_ros_ns
            return 0.0 if now is None or reference is None else max(now - reference, 0) / NS_PER_S

        last_ros, last_wall = self.last_frame if self.last_frame is not None else (None, start_wall)
        return Silence(
            frames_s=since(last_ros),
            solutions_s=since(self.last_solution_ros_ns),
            frames_wall_s=max(wall_ns - last_wall, 0) / NS_PER_S,
            frames_seen=self.frames,
        )

    def no_frames(self, ros_ns: int, wall_ns: int) -> str:
        """Empty while frames come; else how long none came, in words."""
        silence = self.silence(ros_ns, wall_ns)
        if silence.frames_s * NS_PER_S > NO_FRAME_TICKS * self.tick_ns:
            what = "since the last frame" if self.frames else "since the start"
            return f"no frame for {silence.frames_s:.0f} s of plant time {what} ({NO_FRAME_TICKS} ticks)"
        if not self.sim_time:
            return ""
        wall_ns_silent = silence.frames_wall_s * NS_PER_S
        if not self.frames:
            if wall_ns_silent > self.wait_ns:
                clock = "" if self.start_ros_ns is not None else " and no plant clock"
                return f"no frame{clock} for {silence.frames_wall_s:.0f} s since the start"
            return ""
        walls = list(self.frame_walls)
        pace = max((b - a for a, b in itertools.pairwise(walls)), default=0)
        if len(walls) >= 2 and wall_ns_silent > max(self.wait_ns, 2 * pace):
            return (
                f"no frame for {silence.frames_wall_s:.0f} s (wall) since the last frame; the plant clock stands still"
            )
        return ""


def without_master(after: np.ndarray, command: np.ndarray, groups: Sequence[np.ndarray]) -> np.ndarray:
    """The read-back with each group whose sum the fuel master sets scaled back to the command's
    total: the master rescales the feeders to its own demand, which is its doing, not a command's."""
    out = np.array(after, dtype=float)
    for members in groups:
        total = float(np.sum(after[members]))
        if np.isfinite(total) and total > 0:
            out[members] = after[members] * float(np.sum(command[members])) / total
    return out


@dataclass(frozen=True)
class FollowCheck:
    """One scan's read-back against the command the plant should hold."""

    followed: bool
    worst: int  # the controllable furthest off (index), -1 when followed
    commanded: float
    read_back: float


class PlantFollowWatch:
    """Whether the plant applies the commands.

    Each frame's read-back of the controllables is compared with the command that answered the
    frame before it (the plant applies a command from the next scan on), after the fuel master's
    common factor is taken out of each group whose sum it sets (``master_groups``). Off by more
    than ``tolerance_moves`` move limits on ``scans`` scans in a row is a cause, which stays
    (latched) until :meth:`acknowledge`: with the controller holding nothing is commanded, so
    nothing could show the plant following again. A scan with nothing to compare (no command, a
    skipped scan, a value not reported) breaks the row, and so does a read-back that is the
    command before (a command that reached the plant after its next scan: late, which the pace
    warning and the audit's plant side name, not a plant that does something else).
    """

    def __init__(
        self,
        names: Sequence[str],
        max_move: np.ndarray,
        master_groups: Sequence[np.ndarray],
        tick_s: float,
        scans: int,
        tolerance_moves: float,
    ) -> None:
        self.names, self.scale = tuple(names), np.where(np.asarray(max_move) > 0, max_move, 1.0)
        self.groups, self.tick_ns = [np.asarray(g) for g in master_groups], round(tick_s * NS_PER_S)
        self.scans, self.tolerance = scans, tolerance_moves
        self.sent: dict[int, np.ndarray] = {}  # answered frame stamp -> command the plant should hold
        self.last_frame_ns: int | None = None
        self.row: list[str] = []  # the scans not followed in a row, in words
        self.before: np.ndarray | None = None  # the command compared at the scan before
        self.cause: HoldCause | None = None

    @classmethod
    def of(cls, setup: ControllerSetup) -> PlantFollowWatch:
        """As the configuration says (``plant_follow``), the master's groups from its sums."""
        catalog, follow = setup.catalog, setup.config.plant_follow
        masters = [np.array(s.members) for s in setup.config.sums if s.equals_signal is not None]
        return cls(
            catalog.controllables, setup.limits.max_move, masters, catalog.tick_s, follow.scans, follow.tolerance_moves
        )

    def commanded(self, answers_ns: int, values: np.ndarray) -> None:
        """A command for the frame of ``answers_ns`` reached the plant's side."""
        self.sent[answers_ns] = np.array(values, dtype=float)
        for old in [s for s in self.sent if s < answers_ns - 4 * self.tick_ns]:
            del self.sent[old]

    def check(self, command: np.ndarray, read_back: np.ndarray) -> FollowCheck:
        after = without_master(np.asarray(read_back, dtype=float), command, self.groups)
        with np.errstate(invalid="ignore"):
            off = np.abs(after - command) / self.scale
        off = np.where(np.isfinite(off), off, 0.0)
        worst = int(np.argmax(off))
        followed = bool(off[worst] <= self.tolerance)
        return FollowCheck(followed, -1 if followed else worst, float(command[worst]), float(after[worst]))

    def frame(self, stamp_ns: int, read_back: np.ndarray) -> HoldCause | None:
        """A new frame's controllables; returns the cause in force (new or latched)."""
        previous, self.last_frame_ns = self.last_frame_ns, stamp_ns
        command = self.sent.pop(previous, None) if previous is not None else None
        next_scan = previous is not None and abs(stamp_ns - previous - self.tick_ns) <= self.tick_ns // 2
        before, self.before = self.before, command
        if command is None or not next_scan or not np.isfinite(read_back).any():
            self.row = []
            return self.cause
        result = self.check(command, read_back)
        if result.followed or (before is not None and self.check(before, read_back).followed):
            self.row = []
            return self.cause
        name = self.names[result.worst]
        self.row.append(
            f"{name} commanded {result.commanded:.4g}, read back {result.read_back:.4g} at {iso_from_ns(stamp_ns)}"
        )
        if len(self.row) >= self.scans and self.cause is None:
            self.cause = HoldCause(
                ReasonCode.PLANT_NOT_FOLLOWING,
                f"{len(self.row)} scans in a row beyond what the fuel master explains ({'; '.join(self.row[-2:])}); "
                "request ON or IDENTIFY again once the DCS follows",
            )
        return self.cause

    def acknowledge(self) -> None:
        """An operator asked to command again: the latched cause is cleared."""
        self.cause, self.row = None, []
