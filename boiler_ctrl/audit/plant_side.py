"""Step 5b, the plant side: what the plant did with each command, from the recording alone.

Each command answers a frame; the next frame's read-back shows what the plant applied. Per
controllable it followed (the read-back equals the command to the configuration's
``plant_follow.tolerance_moves`` of a move limit), or did something else. A command the plant did
not follow, beyond what the audit can explain (the fuel master below; a command the DCS bridge
recorded as not forwarded), is a finding: on ``plant_follow.scans`` commands in a row (what makes
the controller hold at run time) a failure, alone a gap (a DCS that refused one command, or
someone else writing its tags for a scan: the recording cannot tell). A command lagged when, of
the controllables it changed, most match an older command and fewer match it: the plant applied
commands a tick or more late, which is how a bridge that mixes scans shows. The plant-side move
is the change of the read-back between the two frames, where the plant did what a command said;
over a move limit (beyond :data:`MOVE_TOL`) it is a failure, as is any lag, naming the first tick,
but a lag within a few ticks of a restart (the restarted node's first commands missing their
scan: ``AuditReport.explained``), which is a gap.

A DCS fuel master holds a group's total: it rescales the commanded feeders to its own demand, and
what that adds is the master's doing, not the command's. A group's sum is taken as the master
leaves it where the configuration says the DCS holds it (``equals_signal``, or
``band_fraction_of_current: 0`` for a DCS without a demand tag) or where the read-back is the
command times one common factor (the median ratio, matched by most members): the factor is taken
out before moves and lateness are judged. Lateness is judged on the controllables no master
rescaled in that tick when there are any (the dampers, when the feeders were rescaled): a
rescaled feeder that happens to come near an older command is no lag.

Open-loop runs (bag or CSV replay) apply nothing and are not checked.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from boiler_ctrl.audit.report import ANY_NODE, AuditReport
from boiler_ctrl.audit.scan import RecordedMessage
from boiler_ctrl.audit.ticks import Tick
from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import Role
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import ControllerSetup

LAG_TICKS_LOOKED_AT = 3
MOVE_TOL = 1e-6  # in move limits: a plant-side move of the limit itself is no failure
MASTER_MATCH = 2 / 3  # of a group's members that must lie on one common factor for it to be the master's
UNTOUCHED = 1e-9  # a factor this close to 1 is no rescaling
OPEN_LOOP_SOURCES = ("bag", "csv")


@dataclass(frozen=True)
class _Judged:
    """What the plant did with one command (kept until the end: the bridge's word that it did not
    forward the command may be recorded after the frame that shows it)."""

    stamp_ns: int
    followed: bool
    not_followed: int  # controllables off the command, not explained by lateness
    what: str  # the one furthest off, in words ('' when none)
    lag_ticks: int
    lagged: int
    largest_move: float  # in move limits, nan when none was judged
    worst: int


class PlantSide:
    """Fed the messages (:meth:`message`, for the bridge's word on each command) and the ticks in
    order (:meth:`tick`); each command is judged once the next frame is there; :meth:`finish`
    writes the result (after the source is known: open loop is not checked)."""

    def __init__(self, setup: ControllerSetup) -> None:
        catalog = setup.catalog
        self.setup = setup
        self.tick_ns = catalog.tick_s * NS_PER_S
        self.scale = np.maximum(setup.limits.max_move, 1e-12)
        self.tolerance = setup.config.plant_follow.tolerance_moves
        self.u_cols = catalog.columns(catalog.controllables)
        held = {s.group for s in setup.config.sums if s.equals_signal is not None or s.band_fraction == 0.0}
        self.groups = [
            (np.array([catalog.controllables.index(m) for m in g.members]), g.name in held)
            for g in catalog.groups.values()
            if g.role is Role.CONTROLLABLE
        ]
        self.previous: Tick | None = None  # the last tick with a frame
        self.commands: list[tuple[int, np.ndarray]] = []
        self.judged: list[_Judged] = []
        self.not_forwarded: set[int] = set()  # frames whose command the bridge did not forward
        self.rescaled = 0

    def message(self, m: RecordedMessage) -> None:
        """The DCS bridge's word on /controller/command_path: any code but FORWARDED."""
        if m.topic == topics.COMMAND_PATH and m.msg.command_code not in (0, ReasonCode.FORWARDED):
            self.not_forwarded.add(int(m.msg.command_stamp.sec) * NS_PER_S + int(m.msg.command_stamp.nanosec))

    def tick(self, tick: Tick) -> None:
        if tick.frame is None:
            return
        previous, self.previous = self.previous, tick
        if previous is not None and previous.command is not None:
            self._judge(previous, tick)

    def finish(self, report: AuditReport, source: str) -> None:
        if self.previous is not None and self.previous.command is not None:
            self._judge(self.previous, None)
            self.previous = None
        if source in OPEN_LOOP_SOURCES:
            report.plant_side = {"checked": False, "why": f"open loop ({source} replay): the plant applied nothing"}
            return
        in_a_row, tick_ns = self.setup.config.plant_follow.scans, self.tick_ns
        side: dict[str, Any] = {"checked": True, "commands_checked": 0, "followed": 0, "not_followed": 0}
        side.update(lagging=0, rescaled_by_master=self.rescaled, not_forwarded=0, unexplained=0)
        largest, over, first_over = 0.0, 0, ""
        # lags beside a restart (True) or not: how many, and the first in words
        lags: dict[bool, int] = {True: 0, False: 0}
        first_lag: dict[bool, str] = {True: "", False: ""}
        unexplained: list[_Judged] = []
        run: list[_Judged] = []
        first_run: list[_Judged] = []
        for j in self.judged:
            if j.stamp_ns in self.not_forwarded:
                side["not_forwarded"] += 1
                run = []
                continue
            side["commands_checked"] += 1
            side["followed"] += int(j.followed)
            side["not_followed"] += j.not_followed
            if j.what:
                unexplained.append(j)
                run = [*run, j] if run and j.stamp_ns - run[-1].stamp_ns <= tick_ns * 1.5 else [j]
                if len(run) >= in_a_row and not first_run:
                    first_run = list(run)
            else:
                run = []
            if j.lag_ticks:
                side["lagging"] += 1
                beside = report.explained(j.stamp_ns, ANY_NODE)
                lags[beside] += 1
                first_lag[beside] = first_lag[beside] or (
                    f"the plant applied the command for {iso_from_ns(j.stamp_ns - j.lag_ticks * round(tick_ns))} "
                    f"after the frame of {iso_from_ns(j.stamp_ns)}: {j.lag_ticks} tick(s) late "
                    f"({j.lagged} controllables)"
                )
            if np.isfinite(j.largest_move):
                largest = max(largest, j.largest_move)
                if j.largest_move > 1.0 + MOVE_TOL:
                    over += 1
                    first_over = first_over or (
                        f"{self.setup.catalog.controllables[j.worst]} moved {j.largest_move:.6g} move limits at "
                        f"the plant after the frame of {iso_from_ns(j.stamp_ns)}"
                    )
        side.update(largest_move_moves=largest, moves_over_limit=over, unexplained=len(unexplained))
        report.plant_side = side
        if first_run:
            report.failures.append(
                f"plant side: the plant did not follow {len(first_run)} commands in a row, beyond what the fuel "
                f"master explains (first: {first_run[0].what}); {len(unexplained)} commands in all"
            )
        elif unexplained:
            report.gaps.append(
                f"plant side: the plant did not follow {len(unexplained)} command(s), beyond what the fuel master "
                f"explains, never {in_a_row} in a row (first: {unexplained[0].what})"
            )
        if lags[False]:
            report.failures.append(f"plant side: {first_lag[False]}; {lags[False]} commands in all")
        if lags[True]:
            # the first commands of a restarted node may miss the DCS scan they were meant for
            report.gaps.append(f"plant side: beside a restart, {first_lag[True]}; {lags[True]} commands in all")
        if first_over:
            report.failures.append(f"plant side: {first_over}; {over} commands in all")

    def _judge(self, tick: Tick, following: Tick | None) -> None:
        command = np.asarray(tick.command.values, dtype=float)
        if command.shape != self.scale.shape:
            return
        older, stamp = self.commands[-LAG_TICKS_LOOKED_AT:], tick.stamp_ns
        self.commands = [*older, (stamp, command)]
        # the next frame in recorded order shows what the plant applied, if it is the next tick
        if following is None or abs(following.stamp_ns - stamp - self.tick_ns) > self.tick_ns / 2:
            return
        scale, tolerance = self.scale, self.tolerance
        now = _good_controllables(tick.frame, self.u_cols)
        after, touched = self._without_master(_good_controllables(following.frame, self.u_cols), command)
        self.rescaled += int(touched.any())
        with np.errstate(invalid="ignore"):
            follows = np.abs(after - command) / scale <= tolerance
        judged = ~touched if (~touched & np.isfinite(after)).any() else np.ones_like(touched)
        lag, lagged = _lag(after, command, follows, older, stamp, self.tick_ns, scale, judged, tolerance)
        off = ~follows & ~lagged & np.isfinite(after)
        what = ""
        if off.any():
            far = int(np.nanargmax(np.where(off, np.abs(after - command) / scale, np.nan)))
            what = (
                f"{self.setup.catalog.controllables[far]} commanded {command[far]:.4g}, read back {after[far]:.4g} "
                f"after the frame of {iso_from_ns(stamp)}"
            )
        with np.errstate(invalid="ignore"):
            move = np.where(follows | lagged, np.abs(after - now) / scale, np.nan)
        worst = int(np.nanargmax(move)) if np.isfinite(move).any() else -1
        self.judged.append(
            _Judged(
                stamp,
                bool(follows.all()),
                int(off.sum()),
                what,
                lag,
                int(lagged.sum()),
                float(move[worst]) if worst >= 0 else float("nan"),
                worst,
            )
        )

    def _without_master(self, after: np.ndarray, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The read-back with each group a master rescaled scaled back to the command, and which
        controllables a master rescaled in this tick."""
        out, touched = after.copy(), np.zeros(after.shape, dtype=bool)
        for members, held in self.groups:
            factor = _master_factor(after[members], command[members], self.scale[members], held, self.tolerance)
            if factor is not None:
                out[members] = after[members] / factor
                touched[members] = abs(factor - 1.0) > UNTOUCHED
        return out, touched


def _master_factor(
    after: np.ndarray, command: np.ndarray, scale: np.ndarray, held: bool, tolerance: float
) -> float | None:
    """The common factor a master applied to this group (None: none to take out): the median
    ratio of read-back to command, where the configuration says the DCS holds the group's sum or
    most members lie on it."""
    usable = np.isfinite(after) & (command > 0)
    if usable.sum() < 2:
        return None
    factor = float(np.median(after[usable] / command[usable]))
    if not np.isfinite(factor) or factor <= 0:
        return None
    on_it = np.abs(after[usable] - factor * command[usable]) / scale[usable] <= tolerance
    return factor if held or on_it.sum() >= MASTER_MATCH * usable.sum() else None


def _good_controllables(frame: Any, u_cols: np.ndarray) -> np.ndarray:
    """The frame's read-back of the controllables, NaN where the frame does not call it good."""
    values = np.asarray(frame.values, dtype=float)
    if values.shape[0] <= int(u_cols.max()):
        return np.full(u_cols.size, np.nan)
    quality = np.asarray(frame.quality, dtype=np.uint8) if len(frame.quality) else np.zeros(values.shape[0])
    return np.where(quality[u_cols] == 0, values[u_cols], np.nan)


def _lag(
    after: np.ndarray,
    command: np.ndarray,
    follows: np.ndarray,
    older: Sequence[tuple[int, np.ndarray]],
    stamp: int,
    tick_ns: float,
    scale: np.ndarray,
    judged: np.ndarray,
    tolerance: float,
) -> tuple[int, np.ndarray]:
    """``(ticks late, controllables matching that older command)``, over the ``judged``
    controllables; ``(0, none)`` when the plant applied this command, or nothing recognisable."""
    for old_stamp, old in reversed(older):
        with np.errstate(invalid="ignore"):
            changed = judged & (np.abs(command - old) / scale > tolerance)
            matches = changed & (np.abs(after - old) / scale <= tolerance)
        informative = int(changed.sum())
        if informative and 2 * int(matches.sum()) >= informative and matches.sum() > (follows & changed).sum():
            return round((stamp - old_stamp) / tick_ns), matches
    return 0, np.zeros(command.shape, dtype=bool)
