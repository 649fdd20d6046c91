"""One definition of valid data: a history is screened by the run time's own input check.

A row the controller would refuse at run time (a critical signal stuck, shed for too many bad
reads, the recovery run after it) is not a row to learn from: a model trained on 100 days of a
dead analyser reading 0 % learns a plant that does not exist, and a controller that refuses
those frames never runs where the model was fitted. A row with a non-critical signal bad is
kept, as the run time keeps it (holding the last good value, which for a stuck signal is the
value it is stuck at); a long stretch of it is named all the same. :func:`screen` feeds the history, in time order, to the same
:class:`~boiler_ctrl.core.validation.FrameValidator` the controller runs, and drops what it
refuses, each row counted under its reason; a signal bad for long stretches is named.

Rows that are already unfit on their own (not a number, out of range, outside the operating
envelope: ``core.features.row_problems``) stay for the training set's own accounting.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.config import InputPolicy
from boiler_ctrl.core.errors import ModelError
from boiler_ctrl.core.features import row_problems
from boiler_ctrl.core.history import PlantHistory, Provenance
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.validation import FrameValidator, InputState

LONG_STRETCH_TICKS = 200  # about a day at 432 s: a signal bad this long is named in a warning


def refused_text(code: ReasonCode) -> str:
    return f"refused by the run time's input check: {code.text}"


@dataclass(frozen=True)
class BadStretch:
    """A signal bad on ``ticks`` screened rows in a row, from ``start_ns`` to ``end_ns``."""

    signal: str
    start_ns: int
    end_ns: int
    ticks: int


@dataclass(frozen=True)
class Screening:
    history: PlantHistory  # what is left: refused rows removed (a removed row is a gap: no window bridges it)
    dropped: dict[str, int]  # rows removed, by reason
    long_stretches: tuple[BadStretch, ...]


def screen(history: PlantHistory, catalog: Catalog, policy: InputPolicy) -> Screening:
    """The history as the run time's input check sees it, frame by frame in time order."""
    validator = FrameValidator(catalog, policy)
    names = tuple(history.names)
    n = len(history)
    refused = np.zeros(n, dtype=bool)
    bad = np.zeros((n, len(catalog.names)), dtype=bool)
    dropped: dict[str, int] = {}
    already_unfit = row_problems(history.values, catalog) >= 0
    index = {name: i for i, name in enumerate(catalog.names)}
    for row in range(n):
        checked = validator.check(names, history.values[row], None, int(history.stamps_ns[row]))
        for name in checked.bad:
            bad[row, index[name]] = True
        if already_unfit[row]:
            continue
        if checked.state is InputState.GOOD:
            continue
        why = refused_text(checked.code)
        refused[row] = True
        dropped[why] = dropped.get(why, 0) + 1
    kept = ~refused
    provenance = history.provenance
    before = dict(provenance.dropped) if provenance is not None else {}
    for why, count in dropped.items():
        before[why] = before.get(why, 0) + count
    screened = PlantHistory(
        history.names,
        history.stamps_ns[kept],
        history.values[kept],
        Provenance(
            provenance.source if provenance is not None else "",
            provenance.read if provenance is not None else n,
            before,
        ),
    )
    return Screening(screened, dropped, _long_stretches(history, catalog, bad))


def _long_stretches(history: PlantHistory, catalog: Catalog, bad: np.ndarray) -> tuple[BadStretch, ...]:
    stretches = []
    for j, name in enumerate(catalog.names):
        column = np.concatenate([[False], bad[:, j], [False]])
        edges = np.flatnonzero(np.diff(column.astype(np.int8)))
        for start, stop in zip(edges[::2], edges[1::2], strict=True):
            if stop - start >= LONG_STRETCH_TICKS:
                stretches.append(
                    BadStretch(name, int(history.stamps_ns[start]), int(history.stamps_ns[stop - 1]), int(stop - start))
                )
    return tuple(stretches)


def policy_document(policy: InputPolicy, catalog: Catalog) -> dict[str, Any]:
    """The input rules a history was screened with, as a model file records them (signal names,
    not indices), so an audit screens the same history the same way."""
    return {
        "critical": [catalog.names[i] for i in policy.critical],
        "max_bad_reads": policy.max_bad_reads,
        "resume_after_good_ticks": policy.resume_after_good_ticks,
        "stuck_ticks": policy.stuck_ticks,
        "max_age_s": policy.max_age_s,
        "noncritical_hold": policy.noncritical_hold,
    }


def screening_policy_of(training: dict[str, Any], catalog: Catalog, source: str) -> InputPolicy | None:
    """The input rules a model's training screened its history with (None: not screened).
    Raises ModelError for a record that does not fit the catalog."""
    document = training.get("screening", {}).get("policy")
    if document is None:
        return None
    try:
        return InputPolicy(
            critical=tuple(catalog.index[name] for name in document["critical"]),
            max_bad_reads=int(document["max_bad_reads"]),
            resume_after_good_ticks=int(document["resume_after_good_ticks"]),
            stuck_ticks=int(document["stuck_ticks"]),
            max_age_s=float(document["max_age_s"]),
            noncritical_hold=bool(document["noncritical_hold"]),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ModelError(f"{source}: training.screening.policy is not input rules of this catalog ({err})") from err
