"""Step 5b, the plant side: what the plant did with each command, from the recording alone.

Each command answers a frame; the next frame's read-back shows what the plant applied. Per
controllable it followed (the read-back equals the command to the configuration's
``plant_follow.tolerance_moves`` of a move limit), or did something else. A command the plant did
not follow, beyond what the audit can explain (the fuel master below; a command the DCS bridge
recorded as not forwarded), is a finding: on ``plant_follow.scans`` commands in a row (what makes
the controller hold at run time) a failure, alone a gap (a DCS that refused one command, or
someone else writing its tags for a scan: the recording cannot tell). A command lagged when, of the controllables it changed, most match an older command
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

from collections.abc import Collection, Sequence
from typing import Any

import numpy as np

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.audit.ticks import Tick
from boiler_ctrl.core.health import without_master
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns
from boiler_ctrl.core.setup import ControllerSetup

LAG_TICKS_LOOKED_AT = 3
MOVE_TOL = 1e-6
OPEN_LOOP_SOURCES = ("bag", "csv")


def check_plant_side(
    report: AuditReport,
    ticks: Sequence[Tick],
    setup: ControllerSetup,
    source: str,
    not_forwarded: Collection[int] = (),
) -> None:
    """``not_forwarded``: stamps of the frames whose command the DCS bridge recorded as not
    forwarded (the plant held what it had)."""
    if source in OPEN_LOOP_SOURCES:
        report.plant_side = {"checked": False, "why": f"open loop ({source} replay): the plant applied nothing"}
        return
    catalog = setup.catalog
    tick_ns, limit = catalog.tick_s * NS_PER_S, setup.limits.max_move
    scale = np.maximum(limit, 1e-12)
    u_cols = catalog.columns(catalog.controllables)
    mastered = [np.array(s.members) for s in setup.config.sums if s.equals_signal is not None]
    framed = [t for t in ticks if t.frame is not None]
    tolerance, in_a_row = setup.config.plant_follow.tolerance_moves, setup.config.plant_follow.scans
    side: dict[str, Any] = {"checked": True, "commands_checked": 0, "followed": 0, "not_followed": 0, "lagging": 0}
    side["not_forwarded"] = side["unexplained"] = 0
    moves: list[float] = []
    first_lag = first_over = ""
    over = 0
    commands: list[tuple[int, np.ndarray]] = []
    unexplained: list[tuple[int, str]] = []  # (stamp, what) of each command the plant did not follow
    run: list[tuple[int, str]] = []
    first_run: list[tuple[int, str]] = []
    for tick, following in zip(framed, [*framed[1:], None] if framed else [], strict=True):
        if tick.command is None:
            continue
        command = np.asarray(tick.command.values, dtype=float)
        older, stamp = commands[-LAG_TICKS_LOOKED_AT:], tick.stamp_ns
        commands.append((stamp, command))
        # the next frame in recorded order shows what the plant applied, if it is the next tick
        if following is None or abs(following.stamp_ns - stamp - tick_ns) > tick_ns / 2:
            run = []
            continue
        if stamp in not_forwarded:
            side["not_forwarded"] += 1
            run = []
            continue
        now = _good_controllables(tick.frame, u_cols)
        after = without_master(_good_controllables(following.frame, u_cols), command, mastered)
        side["commands_checked"] += 1
        with np.errstate(invalid="ignore"):
            follows = np.abs(after - command) / scale <= tolerance
        lag, lagged = _lag(after, command, follows, older, stamp, tick_ns, scale, tolerance)
        side["followed"] += int(follows.all())
        off = ~follows & ~lagged & np.isfinite(after)
        side["not_followed"] += int(np.sum(off))
        if off.any():
            worst = int(np.nanargmax(np.where(off, np.abs(after - command) / scale, np.nan)))
            what = (
                f"{catalog.controllables[worst]} commanded {command[worst]:.4g}, read back {after[worst]:.4g} "
                f"after the frame of {iso_from_ns(stamp)}"
            )
            unexplained.append((stamp, what))
            run = [*run, (stamp, what)] if run and stamp - run[-1][0] <= tick_ns * 1.5 else [(stamp, what)]
            if len(run) >= in_a_row and not first_run:
                first_run = list(run)
        else:
            run = []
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
    side["unexplained"] = len(unexplained)
    report.plant_side = side
    if first_run:
        report.failures.append(
            f"plant side: the plant did not follow {len(first_run)} commands in a row, beyond what the fuel master "
            f"explains (first: {first_run[0][1]}); {len(unexplained)} commands in all"
        )
    elif unexplained:
        report.gaps.append(
            f"plant side: the plant did not follow {len(unexplained)} command(s), beyond what the fuel master "
            f"explains, never {in_a_row} in a row (first: {unexplained[0][1]})"
        )
    if first_lag:
        report.failures.append(f"plant side: {first_lag}; {side['lagging']} commands in all")
    if first_over:
        report.failures.append(f"plant side: {first_over}; {over} commands in all")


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
    tolerance: float,
) -> tuple[int, np.ndarray]:
    """``(ticks late, controllables matching that older command)``; ``(0, none)`` when the plant
    applied this command, or nothing recognisable."""
    for old_stamp, old in reversed(older):
        with np.errstate(invalid="ignore"):
            changed = np.abs(command - old) / scale > tolerance
            matches = changed & (np.abs(after - old) / scale <= tolerance)
        informative = int(changed.sum())
        if informative and 2 * int(matches.sum()) >= informative and matches.sum() > (follows & changed).sum():
            return round((stamp - old_stamp) / tick_ns), matches
    return 0, np.zeros(command.shape, dtype=bool)
