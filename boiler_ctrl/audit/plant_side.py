"""Step 5b, the plant side: what the plant did with each command, from the recording alone.

Each command answers a frame; the next frame's read-back shows what the plant applied. Per
controllable it followed (the read-back equals the command to ``READBACK_TOL_MOVES`` of a move
limit), or did something else (a DCS in manual): counted, not failed. A command lagged when, of
the controllables it changed, most match an older command and fewer match it: the plant applied
commands a tick or more late, which is how a bridge that mixes scans shows. The plant-side move
is the change of the read-back between the two frames, where the plant did what a command said;
over a move limit (beyond :data:`MOVE_TOL`) it is a failure, as is any lag, naming the first tick.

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
from typing import Any

import numpy as np

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.audit.ticks import Tick
from boiler_ctrl.core.catalog import Role
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns
from boiler_ctrl.core.setup import ControllerSetup

READBACK_TOL_MOVES = 0.05  # a read-back this close to a command (in its move limits) applied it
LAG_TICKS_LOOKED_AT = 3
MOVE_TOL = 1e-6  # in move limits: a plant-side move of the limit itself is no failure
MASTER_MATCH = 2 / 3  # of a group's members that must lie on one common factor for it to be the master's
UNTOUCHED = 1e-9  # a factor this close to 1 is no rescaling
OPEN_LOOP_SOURCES = ("bag", "csv")


class PlantSide:
    """Fed the ticks in order (:meth:`tick`); each command is judged once the next frame is there;
    :meth:`finish` writes the result (after the source is known: open loop is not checked)."""

    def __init__(self, setup: ControllerSetup) -> None:
        catalog = setup.catalog
        self.setup = setup
        self.tick_ns = catalog.tick_s * NS_PER_S
        self.scale = np.maximum(setup.limits.max_move, 1e-12)
        self.u_cols = catalog.columns(catalog.controllables)
        held = {s.group for s in setup.config.sums if s.equals_signal is not None or s.band_fraction == 0.0}
        self.groups = [
            (np.array([catalog.controllables.index(m) for m in g.members]), g.name in held)
            for g in catalog.groups.values()
            if g.role is Role.CONTROLLABLE
        ]
        self.previous: Tick | None = None  # the last tick with a frame
        self.commands: list[tuple[int, np.ndarray]] = []
        self.side: dict[str, Any] = {
            "checked": True,
            "commands_checked": 0,
            "followed": 0,
            "not_followed": 0,
            "lagging": 0,
            "rescaled_by_master": 0,
        }
        self.largest = 0.0
        self.over = 0
        self.first_lag = self.first_over = ""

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
        side = self.side
        side["largest_move_moves"] = self.largest
        side["moves_over_limit"] = self.over
        report.plant_side = side
        if self.first_lag:
            report.failures.append(f"plant side: {self.first_lag}; {side['lagging']} commands in all")
        if self.first_over:
            report.failures.append(f"plant side: {self.first_over}; {self.over} commands in all")

    def _judge(self, tick: Tick, following: Tick | None) -> None:
        command = np.asarray(tick.command.values, dtype=float)
        if command.shape != self.scale.shape:
            return
        older, stamp = self.commands[-LAG_TICKS_LOOKED_AT:], tick.stamp_ns
        self.commands = [*older, (stamp, command)]
        # the next frame in recorded order shows what the plant applied, if it is the next tick
        if following is None or abs(following.stamp_ns - stamp - self.tick_ns) > self.tick_ns / 2:
            return
        scale, side = self.scale, self.side
        now = _good_controllables(tick.frame, self.u_cols)
        after, touched = self._without_master(_good_controllables(following.frame, self.u_cols), command)
        side["commands_checked"] += 1
        side["rescaled_by_master"] += int(touched.any())
        with np.errstate(invalid="ignore"):
            follows = np.abs(after - command) / scale <= READBACK_TOL_MOVES
        judged = ~touched if (~touched & np.isfinite(after)).any() else np.ones_like(touched)
        lag, lagged = _lag(after, command, follows, older, stamp, self.tick_ns, scale, judged)
        side["followed"] += int(follows.all())
        side["not_followed"] += int(np.sum(~follows & ~lagged & np.isfinite(after)))
        if lag:
            side["lagging"] += 1
            self.first_lag = self.first_lag or (
                f"the plant applied the command for {iso_from_ns(stamp - lag * round(self.tick_ns))} "
                f"after the frame of {iso_from_ns(stamp)}: {lag} tick(s) late ({int(lagged.sum())} controllables)"
            )
        with np.errstate(invalid="ignore"):
            move = np.where(follows | lagged, np.abs(after - now) / scale, np.nan)
        if np.isfinite(move).any():
            worst = int(np.nanargmax(move))
            self.largest = max(self.largest, float(move[worst]))
            if move[worst] > 1.0 + MOVE_TOL:
                self.over += 1
                self.first_over = self.first_over or (
                    f"{self.setup.catalog.controllables[worst]} moved {move[worst]:.6g} move limits at the plant "
                    f"after the frame of {iso_from_ns(stamp)}"
                )

    def _without_master(self, after: np.ndarray, command: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The read-back with each group a master rescaled scaled back to the command, and which
        controllables a master rescaled in this tick."""
        out, touched = after.copy(), np.zeros(after.shape, dtype=bool)
        for members, held in self.groups:
            factor = _master_factor(after[members], command[members], self.scale[members], held)
            if factor is not None:
                out[members] = after[members] / factor
                touched[members] = abs(factor - 1.0) > UNTOUCHED
        return out, touched


def _master_factor(after: np.ndarray, command: np.ndarray, scale: np.ndarray, held: bool) -> float | None:
    """The common factor a master applied to this group (None: none to take out): the median
    ratio of read-back to command, where the configuration says the DCS holds the group's sum or
    most members lie on it."""
    usable = np.isfinite(after) & (command > 0)
    if usable.sum() < 2:
        return None
    factor = float(np.median(after[usable] / command[usable]))
    if not np.isfinite(factor) or factor <= 0:
        return None
    on_it = np.abs(after[usable] - factor * command[usable]) / scale[usable] <= READBACK_TOL_MOVES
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
) -> tuple[int, np.ndarray]:
    """``(ticks late, controllables matching that older command)``, over the ``judged``
    controllables; ``(0, none)`` when the plant applied this command, or nothing recognisable."""
    for old_stamp, old in reversed(older):
        with np.errstate(invalid="ignore"):
            changed = judged & (np.abs(command - old) / scale > READBACK_TOL_MOVES)
            matches = changed & (np.abs(after - old) / scale <= READBACK_TOL_MOVES)
        informative = int(changed.sum())
        if informative and 2 * int(matches.sum()) >= informative and matches.sum() > (follows & changed).sum():
            return round((stamp - old_stamp) / tick_ns), matches
    return 0, np.zeros(command.shape, dtype=bool)
