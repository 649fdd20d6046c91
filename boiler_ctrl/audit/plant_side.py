"""Step 5b, the plant side: what the plant did with each command, from the recording alone.

Each command answers a frame; the next frame's read-back shows what the plant applied. Per
controllable it followed (the read-back equals the command to ``READBACK_TOL_MOVES`` of a move
limit), or did something else (a DCS in manual, a fuel master rescaling the feeders): counted,
not failed. A command lagged when, of the controllables it changed, most match an older command
and fewer match it: the plant applied commands a tick or more late, which is how a bridge that
mixes scans shows. Decided over the whole command, so a rescaled feeder that happens to come near
an older value is no lag. The plant-side move is the change of
the read-back between the two frames, where the plant did what a command said; over a move limit
it is a failure, as is any lag, naming the first tick.

A group whose sum must equal a signal (the fuel master's demand) is taken as the master leaves
it: the master rescales the feeders to its own total, which is its doing, not the command's; the
read-back is compared with the command after that common factor is taken out.

Open-loop runs (bag or CSV replay) apply nothing and are not checked.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.audit.ticks import Tick
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns
from boiler_ctrl.core.setup import ControllerSetup

READBACK_TOL_MOVES = 0.05  # a read-back this close to a command (in its move limits) applied it
LAG_TICKS_LOOKED_AT = 3
MOVE_TOL = 1e-6
OPEN_LOOP_SOURCES = ("bag", "csv")


def check_plant_side(report: AuditReport, ticks: Sequence[Tick], setup: ControllerSetup, source: str) -> None:
    if source in OPEN_LOOP_SOURCES:
        report.plant_side = {"checked": False, "why": f"open loop ({source} replay): the plant applied nothing"}
        return
    catalog = setup.catalog
    tick_ns, limit = catalog.tick_s * NS_PER_S, setup.limits.max_move
    scale = np.maximum(limit, 1e-12)
    u_cols = catalog.columns(catalog.controllables)
    mastered = [np.array(s.members) for s in setup.config.sums if s.equals_signal is not None]
    framed = [t for t in ticks if t.frame is not None]
    side: dict[str, Any] = {"checked": True, "commands_checked": 0, "followed": 0, "not_followed": 0, "lagging": 0}
    moves: list[float] = []
    first_lag = first_over = ""
    over = 0
    commands: list[tuple[int, np.ndarray]] = []
    for tick, following in zip(framed, [*framed[1:], None] if framed else [], strict=True):
        if tick.command is None:
            continue
        command = np.asarray(tick.command.values, dtype=float)
        older, stamp = commands[-LAG_TICKS_LOOKED_AT:], tick.stamp_ns
        commands.append((stamp, command))
        # the next frame in recorded order shows what the plant applied, if it is the next tick
        if following is None or abs(following.stamp_ns - stamp - tick_ns) > tick_ns / 2:
            continue
        now = _good_controllables(tick.frame, u_cols)
        after = _without_master(_good_controllables(following.frame, u_cols), command, mastered)
        side["commands_checked"] += 1
        with np.errstate(invalid="ignore"):
            follows = np.abs(after - command) / scale <= READBACK_TOL_MOVES
        lag, lagged = _lag(after, command, follows, older, stamp, tick_ns, scale)
        side["followed"] += int(follows.all())
        side["not_followed"] += int(np.sum(~follows & ~lagged & np.isfinite(after)))
        if lag:
            side["lagging"] += 1
            first_lag = first_lag or (
                f"the plant applied the command for {iso_from_ns(stamp - lag * round(tick_ns))} "
                f"after the frame of {iso_from_ns(stamp)}: {lag} tick(s) late ({int(lagged.sum())} controllables)"
            )
        with np.errstate(invalid="ignore"):
            move = np.where(follows | lagged, np.abs(after - now) / scale, np.nan)
        if np.isfinite(move).any():
            worst = int(np.nanargmax(move))
            moves.append(float(move[worst]))
            if move[worst] > 1.0 + MOVE_TOL:
                over += 1
                first_over = first_over or (
                    f"{catalog.controllables[worst]} moved {move[worst]:.3g} move limits at the plant "
                    f"after the frame of {iso_from_ns(stamp)}"
                )
    side["largest_move_moves"] = max(moves, default=0.0)
    side["moves_over_limit"] = over
    report.plant_side = side
    if first_lag:
        report.failures.append(f"plant side: {first_lag}; {side['lagging']} commands in all")
    if first_over:
        report.failures.append(f"plant side: {first_over}; {over} commands in all")


def _without_master(after: np.ndarray, command: np.ndarray, groups: Sequence[np.ndarray]) -> np.ndarray:
    """The read-back with each master-summed group scaled back to the command's total."""
    out = after.copy()
    for members in groups:
        total = float(np.sum(after[members]))
        if np.isfinite(total) and total > 0:
            out[members] = after[members] * float(np.sum(command[members])) / total
    return out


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
) -> tuple[int, np.ndarray]:
    """``(ticks late, controllables matching that older command)``; ``(0, none)`` when the plant
    applied this command, or nothing recognisable."""
    for old_stamp, old in reversed(older):
        with np.errstate(invalid="ignore"):
            changed = np.abs(command - old) / scale > READBACK_TOL_MOVES
            matches = changed & (np.abs(after - old) / scale <= READBACK_TOL_MOVES)
        informative = int(changed.sum())
        if informative and 2 * int(matches.sum()) >= informative and matches.sum() > (follows & changed).sum():
            return round((stamp - old_stamp) / tick_ns), matches
    return 0, np.zeros(command.shape, dtype=bool)
