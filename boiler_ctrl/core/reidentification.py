"""Re-identification from the controller's own recordings: a validity region that grows only by a
bounded step, and only where the compensated prediction errors stayed small.

A retrained model's data region (where the merged history and recordings went) is only a
proposal. Each side of each controllable's range, and of each controllable group's sum, may move
outwards by at most ``max_step_fraction`` of the previous span per re-identification, and only
when the recordings hold at least ``min_ticks`` ticks beyond that side whose compensated
prediction errors were no worse than ``max_error_ratio`` times those of the ticks where that
range's value was inside its previous limits. A side that does not qualify keeps its previous limit; a side the data no longer
reaches shrinks freely (that only makes the controller more careful). Every side's decision is
kept with its reason, for the model's provenance.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, replace
from enum import Enum
from typing import Any

import numpy as np

from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.model import LinearModelSet, ValidityRegion

REGION_RULE = "bounded growth from the previous model's region"
DATA_RULE = "the data's region (no --previous)"


@dataclass(frozen=True)
class GrowthPolicy:
    max_step_fraction: float = 0.1  # of the previous span, per side, per re-identification
    max_error_ratio: float = 1.5  # error RMS beyond a side / inside the previous range
    min_ticks: int = 20  # ticks beyond a side needed as evidence

    def __post_init__(self) -> None:
        if not (0.0 <= self.max_step_fraction <= 1.0 and self.max_error_ratio > 0 and self.min_ticks >= 1):
            raise DataError(
                "region growth: max step fraction must be in [0, 1], the error ratio above 0 and min ticks at least 1"
            )


@dataclass(frozen=True)
class Evidence:
    """The recordings' ticks: the controllables as applied and the compensated prediction error.

    ``u`` (ticks, controllables) in units; ``error`` (ticks,) the RMS over targets of the
    compensated one-tick prediction error, each target's in units of its validation RMS.
    """

    u: np.ndarray
    error: np.ndarray

    def __post_init__(self) -> None:
        if self.u.ndim != 2 or self.error.shape != (self.u.shape[0],):
            raise DataError(f"region evidence: u {self.u.shape} and error {self.error.shape} do not match")


class Verdict(Enum):
    GREW = "grew"  # moved outwards, by the data's reach or the step, whichever is smaller
    HELD = "held"  # the data went beyond, the evidence did not allow it
    SHRANK = "shrank"  # the data no longer reaches the previous limit
    SAME = "same"


@dataclass(frozen=True)
class SideDecision:
    name: str  # a controllable, or "sum of GROUP"
    side: str  # "low" or "high"
    previous: float
    proposed: float
    granted: float
    ticks_beyond: int
    error_ratio: float  # nan without ticks beyond
    verdict: Verdict
    reason: str

    def document(self) -> dict[str, Any]:
        return {
            "name": self.name,
            "side": self.side,
            "previous": self.previous,
            "proposed": self.proposed,
            "granted": self.granted,
            "ticks_beyond": self.ticks_beyond,
            "error_ratio": None if np.isnan(self.error_ratio) else self.error_ratio,
            "verdict": self.verdict.value,
            "reason": self.reason,
        }


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2))) if values.size else float("nan")


def recorded_evidence(
    model: LinearModelSet, gain: np.ndarray, offset: np.ndarray, u_next: np.ndarray, y_next: np.ndarray
) -> Evidence:
    """The evidence of recorded predictions (shapes as :func:`compensated_errors`), each target's
    error in units of ``model``'s validation RMS."""
    scale = np.sqrt([fit.validation_mse for fit in model.fits])
    return Evidence(u_next, compensated_errors(gain, offset, u_next, y_next, scale))


def compensated_errors(
    gain: np.ndarray, offset: np.ndarray, u_next: np.ndarray, y_next: np.ndarray, scale: np.ndarray
) -> np.ndarray:
    """Per tick, the RMS over targets of ``(y_next - (gain @ u_next + offset)) / scale``.

    ``gain`` (ticks, targets, controllables), ``offset`` (ticks, targets): each tick's recorded
    affine prediction; ``u_next`` (ticks, controllables) and ``y_next`` (ticks, targets): what the
    next frame showed; ``scale`` (targets,): each target's validation RMS. Returns (ticks,).
    """
    predicted = np.einsum("tkc,tc->tk", gain, u_next) + offset
    return np.asarray(np.sqrt(np.mean(((y_next - predicted) / scale) ** 2, axis=1)))


@dataclass(frozen=True)
class _Side:
    """One side's limits and the recorded ticks beyond its previous limit."""

    name: str
    side: str  # "low" or "high"
    previous: float
    proposed: float
    span: float  # the previous range's width
    ticks: int
    error_ratio: float  # nan without ticks beyond

    def decide(self, policy: GrowthPolicy) -> SideDecision:
        outward = self.proposed < self.previous if self.side == "low" else self.proposed > self.previous
        if not outward:
            verdict = Verdict.SAME if self.proposed == self.previous else Verdict.SHRANK
            return self._decision(self.proposed, verdict, "the data reach no further")
        if self.ticks < policy.min_ticks:
            return self._decision(
                self.previous, Verdict.HELD, f"{self.ticks} ticks beyond in the recordings, {policy.min_ticks} needed"
            )
        if np.isnan(self.error_ratio):
            return self._decision(self.previous, Verdict.HELD, "no tick inside the previous range to compare with")
        if not self.error_ratio <= policy.max_error_ratio:
            reason = f"errors beyond {self.error_ratio:.2f} x those inside, at most {policy.max_error_ratio:g} allowed"
            return self._decision(self.previous, Verdict.HELD, reason)
        step = policy.max_step_fraction * self.span
        if self.side == "low":
            granted = max(self.proposed, self.previous - step)
        else:
            granted = min(self.proposed, self.previous + step)
        bounded = "by the step" if granted != self.proposed else "to the data"
        reason = f"{self.ticks} ticks beyond, errors {self.error_ratio:.2f} x those inside; grown {bounded}"
        return self._decision(granted, Verdict.GREW, reason)

    def _decision(self, granted: float, verdict: Verdict, reason: str) -> SideDecision:
        return SideDecision(
            self.name, self.side, self.previous, self.proposed, granted, self.ticks, self.error_ratio, verdict, reason
        )


def _range(
    name: str, previous: tuple[float, float], proposed: tuple[float, float], values: np.ndarray, error: np.ndarray
) -> tuple[_Side, _Side]:
    """Both sides of one range; the errors beyond a side are compared with those of the ticks
    where this range's value was inside its previous limits."""
    span = previous[1] - previous[0]
    below, above = values < previous[0], values > previous[1]
    inside_rms = _rms(error[~below & ~above])

    def ratio(mask: np.ndarray) -> float:
        return _rms(error[mask]) / inside_rms if mask.any() and inside_rms > 0 else float("nan")

    return (
        _Side(name, "low", previous[0], proposed[0], span, int(below.sum()), ratio(below)),
        _Side(name, "high", previous[1], proposed[1], span, int(above.sum()), ratio(above)),
    )


def grown_region(
    previous: ValidityRegion, proposed: ValidityRegion, evidence: Evidence, catalog: Catalog, policy: GrowthPolicy
) -> tuple[ValidityRegion, tuple[SideDecision, ...]]:
    """The region the new model may use, and every side's decision. Raises DataError without
    any recorded tick to judge by."""
    u, error = evidence.u, evidence.error
    if not error.size:
        raise DataError("region growth: the recordings hold no valid prediction followed by its frame")
    ranges = [
        _range(name, (float(previous.lower[i]), float(previous.upper[i])), _limits(proposed, i), u[:, i], error)
        for i, name in enumerate(catalog.controllables)
    ]
    groups = [g for g in catalog.groups.values() if g.role is Role.CONTROLLABLE and g.name in previous.group_sums]
    for g in groups:
        total = u[:, [catalog.controllables.index(m) for m in g.members]].sum(axis=1)
        ranges.append(
            _range(f"sum of {g.name}", previous.group_sums[g.name], proposed.group_sums[g.name], total, error)
        )
    decisions = []
    for low_side, high_side in ranges:
        low, high = low_side.decide(policy), high_side.decide(policy)
        # a range the data left entirely on one side would invert: it keeps its previous limits
        decisions.append((_kept(low), _kept(high)) if low.granted > high.granted else (low, high))
    n = len(catalog.controllables)
    region = ValidityRegion(
        lower=np.array([low.granted for low, _ in decisions[:n]]),
        upper=np.array([high.granted for _, high in decisions[:n]]),
        group_sums={g.name: (low.granted, high.granted) for g, (low, high) in zip(groups, decisions[n:], strict=True)},
    )
    return region, tuple(d for pair in decisions for d in pair)


def _limits(region: ValidityRegion, i: int) -> tuple[float, float]:
    return float(region.lower[i]), float(region.upper[i])


def _kept(decision: SideDecision) -> SideDecision:
    return replace(
        decision, granted=decision.previous, verdict=Verdict.HELD, reason="the data moved past the whole previous range"
    )


def region_decision(
    previous: LinearModelSet, proposed: ValidityRegion, evidence: Evidence, catalog: Catalog, policy: GrowthPolicy
) -> tuple[ValidityRegion, dict[str, Any]]:
    """The region a model re-identified from ``previous`` may use, and the record of the decision
    its model file keeps (``training.region``). Raises DataError without any recorded tick."""
    grown, decisions = grown_region(previous.validity, proposed, evidence, catalog, policy)
    return grown, {
        "rule": REGION_RULE,
        "previous_model_sha256": previous.sha256,
        "policy": asdict(policy),
        "evidence_ticks": int(evidence.error.size),
        "sides": [d.document() for d in decisions if d.verdict is not Verdict.SAME],
    }


def policy_of(document: Any) -> GrowthPolicy:
    """The growth policy a region record states. Raises DataError when it is not one."""
    if not isinstance(document, dict) or set(document) != set(asdict(GrowthPolicy())):
        raise DataError(f"the region record's policy {document!r} is not a growth policy")
    try:
        return GrowthPolicy(
            float(document["max_step_fraction"]), float(document["max_error_ratio"]), int(document["min_ticks"])
        )
    except (TypeError, ValueError) as err:
        raise DataError(f"the region record's policy {document!r} is not a growth policy ({err})") from err


def proposed_region(previous: ValidityRegion, sides: Any, catalog: Catalog) -> ValidityRegion:
    """The data's region as a region record states it: each side it lists at its ``proposed``
    value, every other side where the previous region had it (a side the record leaves out did
    not move). Raises DataError for a record that names no range of the catalog."""
    lower, upper = previous.lower.astype(float).copy(), previous.upper.astype(float).copy()
    sums = {name: list(limits) for name, limits in previous.group_sums.items()}
    if not isinstance(sides, list):
        raise DataError("the region record's sides are not a list")
    for side in sides:
        try:
            name, which, value = str(side["name"]), str(side["side"]), float(side["proposed"])
        except (KeyError, TypeError, ValueError) as err:
            raise DataError(f"the region record's side {side!r} is malformed ({err})") from err
        k = 0 if which == "low" else 1 if which == "high" else None
        if k is None:
            raise DataError(f"the region record's side {side!r} is neither low nor high")
        if name.startswith("sum of ") and name[7:] in sums:
            sums[name[7:]][k] = value
        elif name in catalog.controllables:
            (lower if k == 0 else upper)[catalog.controllables.index(name)] = value
        else:
            raise DataError(f"the region record names {name!r}, no range of the catalog")
    return ValidityRegion(lower, upper, {name: (low, high) for name, (low, high) in sums.items()})
