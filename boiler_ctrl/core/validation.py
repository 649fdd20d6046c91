"""Input validation per frame and per signal, Profit-style: count consecutive bad reads per signal,
shed to HOLD when a critical signal stays bad, resume only after a run of good frames.

Frame-level faults (mismatched lengths, duplicate names, a stamp repeated, going backwards or too
old) refuse the whole frame, which counts as a bad read of every critical signal. Signal-level
faults: not finite, outside the catalog's valid range, flagged bad or stale by the source,
missing from the frame, stuck (the same value for ``stuck_ticks`` frames; targets and measured
signals only, since a setpoint may rightly stay put). Non-critical signals that are bad are held
at their last good value, or drop the tick, as configured.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

import numpy as np

from boiler_ctrl.core.assembly import TagQuality
from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.config import InputPolicy
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.core.reasons import ReasonCode


class InputState(enum.IntEnum):
    """Numbers match ``Prediction.INPUT_*``."""

    GOOD = 0  # use the frame
    DEGRADED = 1  # drop this tick (no command), do not shed
    SHED = 2  # critical input bad for too long: HOLD


def received_input_state(value: object) -> tuple[InputState, str]:
    """A received ``input_state`` and '', or, for a value that is none (a forged message's: it must
    not raise inside a callback), DEGRADED (neither sheds nor resumes) and what is wrong."""
    try:
        return InputState(int(value)), ""  # type: ignore[call-overload]
    except (TypeError, ValueError):
        return InputState.DEGRADED, f"input state {value!r} is none of {[s.value for s in InputState]}"


@dataclass(frozen=True)
class ValidatedFrame:
    values: np.ndarray  # catalog order, non-critical bad signals replaced by their last good value
    state: InputState
    code: ReasonCode  # UNSPECIFIED when GOOD, else why the frame cannot be used
    reason: str  # empty when GOOD
    bad: tuple[str, ...]  # signals bad in this frame


class FrameValidator:
    def __init__(self, catalog: Catalog, policy: InputPolicy) -> None:
        self.catalog, self.policy = catalog, policy
        n = len(catalog.names)
        self.critical = np.zeros(n, dtype=bool)
        self.critical[list(policy.critical)] = True
        self.stuck_checked = np.array([s.role is not Role.CONTROLLABLE for s in catalog.signals])
        self.bad_reads = np.zeros(n, dtype=np.int64)
        self.same_count = np.zeros(n, dtype=np.int64)
        self.previous = np.full(n, np.nan)
        self.last_good = np.full(n, np.nan)
        self.last_stamp_ns: int | None = None
        self.shed = False
        self.good_streak = 0

    def _left_behind(self, now_ns: int | None) -> bool:
        """The last frame taken is now far ahead of this node's clock: taken under a clock that
        has come back since (a forged jump the frames did not follow), it is no longer the plant's
        present, and a frame behind it is not "going backwards" (else none ever would be taken)."""
        limit_ns = self.policy.max_age_s * NS_PER_S
        return bool(now_ns and self.last_stamp_ns is not None and self.last_stamp_ns - now_ns > limit_ns)

    def check(
        self,
        names: tuple[str, ...],
        values: np.ndarray,
        quality: np.ndarray | None,
        stamp_ns: int,
        now_ns: int | None = None,
        age_s: np.ndarray | None = None,
    ) -> ValidatedFrame:
        """Validate one frame as received (names, values, quality and ``age_s`` in the sender's order)."""
        catalog, n = self.catalog, len(self.catalog.names)
        frame_fault = ""
        if len(names) != len(values) or (quality is not None and len(quality) not in (0, len(names))):
            frame_fault = f"mismatched lengths: {len(names)} names, {len(values)} values"
        elif len(set(names)) != len(names):
            frame_fault = "a signal name appears twice"
        elif self.last_stamp_ns is not None and stamp_ns == self.last_stamp_ns:
            frame_fault = "stamp repeated"
        elif self.last_stamp_ns is not None and stamp_ns < self.last_stamp_ns and not self._left_behind(now_ns):
            frame_fault = "stamp went backwards"
        elif now_ns is not None and now_ns - stamp_ns > self.policy.max_age_s * NS_PER_S:
            frame_fault = f"frame {(now_ns - stamp_ns) / NS_PER_S:.0f} s old (limit {self.policy.max_age_s:g} s)"
        elif now_ns and stamp_ns - now_ns > self.policy.max_age_s * NS_PER_S:
            # taken, it would make every genuine frame after it "went backwards", for good (a clock
            # at 0 is a sim clock before its first message: nothing to measure against yet)
            frame_fault = (
                f"frame stamped {(stamp_ns - now_ns) / NS_PER_S:.0f} s ahead of this node's clock "
                f"(limit {self.policy.max_age_s:g} s)"
            )
        if frame_fault:
            bad = self.critical.copy()
            ordered = np.full(n, np.nan)
            kinds = dict.fromkeys(np.flatnonzero(bad).tolist(), frame_fault)
        else:
            self.last_stamp_ns = stamp_ns
            index = catalog.index
            ordered = np.full(n, np.nan)
            flags = np.zeros(n, dtype=np.uint8)
            ages = np.full(n, np.nan)
            present = np.zeros(n, dtype=bool)
            for k, name in enumerate(names):
                i = index.get(name)
                if i is not None:
                    ordered[i] = float(values[k])
                    present[i] = True
                    if quality is not None and len(quality):
                        flags[i] = quality[k]
                    if age_s is not None and len(age_s) == len(names):
                        ages[i] = age_s[k]
            kinds = {}
            with np.errstate(invalid="ignore"):
                finite = np.isfinite(ordered)
                in_range = (ordered >= catalog.valid_min) & (ordered <= catalog.valid_max)
            same = finite & (ordered == self.previous)
            self.same_count = np.where(same, self.same_count + 1, 0)
            self.previous = ordered.copy()
            for i in range(n):
                if not present[i]:
                    kinds[i] = "missing from the frame"
                elif not finite[i]:
                    kinds[i] = "not a finite number"
                elif not in_range[i]:
                    kinds[i] = (
                        f"{ordered[i]:.6g} outside the valid range [{catalog.valid_min[i]:g}, {catalog.valid_max[i]:g}]"
                    )
                elif flags[i]:
                    kinds[i] = _flagged(int(flags[i]), float(ages[i]))
                elif self.stuck_checked[i] and self.same_count[i] >= self.policy.stuck_ticks:
                    kinds[i] = f"stuck at {ordered[i]:.6g} for {int(self.same_count[i]) + 1} frames"
            bad = np.zeros(n, dtype=bool)
            bad[list(kinds)] = True
        self.bad_reads = np.where(bad, self.bad_reads + 1, 0)
        good = ~bad
        self.last_good[good] = ordered[good]
        names_bad = tuple(catalog.names[i] for i in np.flatnonzero(bad))
        critical_bad = np.flatnonzero(bad & self.critical)
        over = [int(i) for i in critical_bad if self.bad_reads[i] > self.policy.max_bad_reads]
        if over:
            worst = max(over, key=lambda i: self.bad_reads[i])
            self.shed, self.good_streak = True, 0
            reason = f"{catalog.names[worst]} bad for {int(self.bad_reads[worst])} reads ({kinds[worst]})"
            return ValidatedFrame(ordered, InputState.SHED, ReasonCode.INPUT_SHED, reason, names_bad)
        if critical_bad.size:
            i = int(critical_bad[0])
            self.good_streak = 0
            shed = self.shed
            return ValidatedFrame(
                ordered,
                InputState.SHED if shed else InputState.DEGRADED,
                ReasonCode.INPUT_SHED if shed else ReasonCode.INPUT_DEGRADED,
                f"{catalog.names[i]} bad ({kinds[i]}), read {int(self.bad_reads[i])} of {self.policy.max_bad_reads} allowed",
                names_bad,
            )
        noncritical_bad = np.flatnonzero(bad & ~self.critical)
        if noncritical_bad.size:
            i = int(noncritical_bad[0])
            if self.policy.noncritical_hold and np.isfinite(self.last_good[noncritical_bad]).all():
                ordered = ordered.copy()
                ordered[noncritical_bad] = self.last_good[noncritical_bad]
            else:
                self.good_streak = 0
                return ValidatedFrame(
                    ordered,
                    InputState.DEGRADED,
                    ReasonCode.INPUT_DEGRADED,
                    f"{catalog.names[i]} bad ({kinds[i]}); tick dropped",
                    names_bad,
                )
        if self.shed:
            self.good_streak += 1
            if self.good_streak < self.policy.resume_after_good_ticks:
                return ValidatedFrame(
                    ordered,
                    InputState.SHED,
                    ReasonCode.INPUT_RECOVERING,
                    f"recovering: {self.good_streak} of {self.policy.resume_after_good_ticks} good frames",
                    names_bad,
                )
            self.shed = False
        return ValidatedFrame(ordered, InputState.GOOD, ReasonCode.UNSPECIFIED, "", names_bad)


def _flagged(quality: int, age_s: float) -> str:
    """What a source's quality flag (``PlantFrame.QUALITY_*``) says, in words."""
    if quality == TagQuality.STALE:
        return "stale: not received in its scan" + (f" ({age_s:.0f} s old)" if np.isfinite(age_s) else "")
    if quality == TagQuality.MISSING:
        return "never received from the source"
    return f"flagged by the source (quality {quality})"
