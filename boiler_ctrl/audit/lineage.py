"""Across recordings: the models in force one after another, and whether each change is proven.

A model change is a new recording: each recording runs one model (its attachment, announced on
/controller/run_info), so the recording's first decision is when that model took effect. A model
re-identified with ``train --previous`` names its parent and the recordings it learned from, by
the SHA-256 of each of their files. Over the recordings given, in the order they ran:

* two recordings must not overlap in time (two controllers on one unit);
* a model that names a parent must follow a recording whose model is that parent;
* each recording a model names must be one of those given, byte for byte (its file hashes), must
  have run the model it says it ran, and must have ended before the model it trained took effect;
* the change itself is decided again: from the parent model (the attachment of the recording
  that ran it) and the recordings named, the same re-identification decision
  (``core.reidentification``) must give exactly the child's region and its ``training.region``
  record (every side's data value, evidence, verdict and reason), under the growth policy the
  record states, which may be no looser than the one the audit allows. A side grown beyond that
  decision, a policy not the one recorded or looser than allowed, or evidence the recordings do
  not hold, fails, naming the side, the values and the reason. The data's region (``proposed``)
  comes from the record, or, when the history the model names (``training.history``, by hash) is
  given, is derived again from that history and the recordings; a first model given its history
  is checked the same way (its region is its data's).

A model without a parent (first identification, a hand-made model) is listed as such. A named
recording is matched by its files' hashes, wherever it lies now: one that is not among those
given is a gap (its change cannot be decided again), and a failure when a recording of the same
directory name is given with other bytes. A model "takes effect" with its first decision,
advisory or not; the change says whether it commanded.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.audit.identity import load_identity
from boiler_ctrl.audit.report import AuditReport, RunModel, exit_code_of, verdict_of
from boiler_ctrl.audit.scan import RecordedMessage, RecordingScan
from boiler_ctrl.audit.ticks import Tick, stamp_ns
from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.history import PlantHistory, iso_from_ns
from boiler_ctrl.core.model import LinearModelSet, ValidityRegion
from boiler_ctrl.core.reidentification import (
    DATA_RULE,
    REGION_RULE,
    GrowthPolicy,
    policy_of,
    proposed_region,
    region_decision,
)
from boiler_ctrl.core.screening import screening_policy_of
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.core.training import data_region, resample
from boiler_ctrl.io.recording import file_hashes
from boiler_ctrl.io.run_reader import merged_history, read_run, recordings_evidence

REGION_TOL = 1e-9  # of a range's span: a region value is the decision's to this
RATIO_TOL = 1e-6  # relative: an error ratio computed again


@dataclass(frozen=True)
class History:
    """A history given to the lineage: where it is, and how it is read for a catalog."""

    path: Path
    load: Callable[[Catalog], PlantHistory]

    @property
    def files(self) -> dict[str, str]:
        return file_hashes(self.path)


@dataclass
class LineageReport:
    runs: list[RunModel] = field(default_factory=list)
    changes: list[str] = field(default_factory=list)
    failures: list[str] = field(default_factory=list)
    gaps: list[str] = field(default_factory=list)

    @property
    def verdict(self) -> str:
        return verdict_of(bool(self.failures), bool(self.gaps))

    @property
    def exit_code(self) -> int:
        return exit_code_of(self.verdict)

    def document(self) -> dict[str, Any]:
        return {
            "verdict": self.verdict,
            "runs": [
                {
                    "run_dir": r.run_dir,
                    "model_sha256": r.model_sha256,
                    "took_effect": iso_from_ns(r.first_decision_ns),
                    "last_decision": iso_from_ns(r.last_decision_ns),
                    "parent_sha256": r.parent_sha256,
                    "trained_from": [t.get("run", "") for t in r.trained_from],
                }
                for r in self.runs
            ],
            "changes": self.changes,
            "failures": self.failures,
            "gaps": self.gaps,
        }


class DecisionSpan:
    """What the lineage needs of one recording, gathered tick by tick: when its decisions began
    and ended, and how many commands it sent."""

    def __init__(self) -> None:
        self.first: int | None = None
        self.last = 0
        self.commands = 0

    def decision(self, stamp: int) -> None:
        self.first = stamp if self.first is None else min(self.first, stamp)
        self.last = max(self.last, stamp)

    def tick(self, tick: Tick) -> None:
        if tick.decision is not None:
            self.decision(tick.stamp_ns)
        self.commands += tick.command is not None

    def run_model(self, run_dir: Path, setup: ControllerSetup, hashes: Mapping[str, str]) -> RunModel | None:
        """None without any decision to place in time."""
        if self.first is None:
            return None
        return RunModel(
            run_dir=str(run_dir),
            model_sha256=setup.model_sha256,
            first_decision_ns=self.first,
            last_decision_ns=self.last,
            commands=self.commands,
            file_hashes=frozenset(hashes.values()),
            parent_sha256=setup.model.parent_sha256,
            trained_from=tuple(setup.model.training.get("recordings", ())),
            model=setup.model,
        )


def run_model(run_dir: Path) -> RunModel | None:
    """What one recording ran, read once (decisions and commands only), or None when its identity
    cannot be read (its own audit says why)."""
    report = AuditReport(run_dir=str(run_dir))
    scan = RecordingScan(report, Path(run_dir), decoded=frozenset({topics.DECISION, topics.SETPOINT}))
    span = DecisionSpan()
    for event in scan:
        if isinstance(event, RecordedMessage) and event.msg is not None:
            if event.topic == topics.DECISION:
                span.decision(stamp_ns(event.msg.source_stamp))
            else:
                span.commands += 1
    setup = load_identity(report, scan.attachments)
    return None if setup is None else span.run_model(Path(run_dir), setup, scan.file_hashes)


def check_lineage(
    run_dirs: Sequence[Path],
    known: Mapping[str, RunModel] | None = None,
    *,
    allowed: GrowthPolicy | None = None,
    histories: Sequence[History] = (),
) -> LineageReport:
    """The lineage over ``run_dirs``; ``known``: by directory, what an audit already found (the
    others are read). ``allowed``: the loosest growth policy a model may state (default: the
    project's); ``histories``: the plant histories models were trained from, matched by hash.
    Raises RecordingError when a directory holds no recording."""
    report = LineageReport()
    for run_dir in run_dirs:
        run = (known or {}).get(str(run_dir)) or run_model(Path(run_dir))
        if run is None:
            report.failures.append(f"lineage: {run_dir}: no model or no decision to place in time")
        else:
            report.runs.append(run)
    report.runs.sort(key=lambda r: r.first_decision_ns)
    seen: dict[frozenset[str], str] = {}
    for run in list(report.runs):
        if run.file_hashes in seen:  # the same files under two names: one recording given twice
            report.failures.append(f"lineage: {run.run_dir} is {seen[run.file_hashes]} again (given twice)")
            report.runs.remove(run)
        seen.setdefault(run.file_hashes, run.run_dir)
    for earlier, later in zip(report.runs, report.runs[1:], strict=False):
        if later.first_decision_ns <= earlier.last_decision_ns:
            report.failures.append(f"lineage: {earlier.run_dir} and {later.run_dir} overlap in time")
    given = {frozenset(h.files.items()): h for h in histories}
    used: set[frozenset[tuple[str, str]]] = set()
    for k, run in enumerate(report.runs):
        before = report.runs[k - 1] if k else None
        if before is not None and before.model_sha256 == run.model_sha256:
            continue
        sources = [_check_source(report, run, named) for named in run.trained_from]
        _check_change(report, before, run)
        history = _history_of(run, given, used)
        _rederive(report, before, run, sources, history, allowed or GrowthPolicy())
    for files, history in given.items():
        if files not in used:
            report.gaps.append(f"lineage: history {history.path} is named by no model of the recordings given")
    return report


def _check_change(report: LineageReport, before: RunModel | None, run: RunModel) -> None:
    when = iso_from_ns(run.first_decision_ns)
    use = f"{run.commands} commands" if run.commands else "advisory only, no command"
    if not run.parent_sha256:
        report.changes.append(f"{when}: model {run.model_sha256[:12]} ({run.run_dir}; {use}), no parent named")
        return
    sources = len(run.trained_from)
    if not sources:
        report.failures.append(
            f"lineage: {run.run_dir} runs a model re-identified from {run.parent_sha256[:12]} that names no "
            "recording it learned from: the growth of its region cannot be checked"
        )
    report.changes.append(
        f"{when}: model {run.model_sha256[:12]} ({run.run_dir}; {use}), re-identified from "
        f"{run.parent_sha256[:12]} on {sources} recording{'s' if sources != 1 else ''}"
    )
    if before is None:
        report.gaps.append(
            f"lineage: no recording given ran {run.parent_sha256[:12]}, the parent of {run.run_dir}, before it"
        )
    elif before.model_sha256 != run.parent_sha256:
        report.failures.append(
            f"lineage: {run.run_dir} runs a model re-identified from {run.parent_sha256[:12]}, but the model in force "
            f"before it ({before.run_dir}) was {before.model_sha256[:12]}"
        )


def _check_source(report: LineageReport, run: RunModel, named: dict[str, Any]) -> RunModel | None:
    """The recording given that ``named`` (an entry of the model's ``training.recordings``) is."""
    hashes = frozenset(str(h) for h in named.get("files", {}).values())
    source = next((r for r in report.runs if r.file_hashes == hashes), None)
    label = f"{run.run_dir}: trained on {named.get('run', '?')}"
    if source is None:
        same_name = [r for r in report.runs if Path(r.run_dir).name == Path(str(named.get("run", ""))).name]
        if same_name:
            report.failures.append(f"lineage: {label}, whose files are not the ones given (hashes differ)")
        else:
            report.gaps.append(f"lineage: {label}, not among the recordings given")
        return None
    if sorted(named.get("models_in_force", [])) != [source.model_sha256]:
        said = ", ".join(str(m)[:12] for m in named.get("models_in_force", []))
        report.failures.append(f"lineage: {label}, said to have run {said}, it ran {source.model_sha256[:12]}")
    if source.last_decision_ns >= run.first_decision_ns:
        report.failures.append(f"lineage: {label}, which had not ended when this model took effect")
    return source


def _history_of(
    run: RunModel, given: Mapping[frozenset[tuple[str, str]], History], used: set[frozenset[tuple[str, str]]]
) -> History | None:
    named = (run.model.training.get("history") or {}) if run.model is not None else {}
    files = frozenset((str(k), str(v)) for k, v in dict(named.get("files") or {}).items())
    history = given.get(files) if files else None
    if history is not None:
        used.add(files)
    return history


def _rederive(
    report: LineageReport,
    before: RunModel | None,
    run: RunModel,
    sources: Sequence[RunModel | None],
    history: History | None,
    allowed: GrowthPolicy,
) -> None:
    """The model change decided again, when the recordings (and the history) given allow it."""
    model = run.model
    if model is None:
        return
    label = f"lineage: {run.run_dir}"
    region = model.training.get("region")
    catalog = model.catalog(f"{run.run_dir} model")
    if catalog is None:
        return
    if not run.parent_sha256:
        if history is None:
            if model.training.get("history"):
                report.changes.append(f"{label}: its region was not derived again (give the history it names)")
            return
        if region not in (None, {"rule": DATA_RULE}):
            report.failures.append(f"{label}: a model without a parent whose region record is {region!r}")
        # trained on recordings too (train --recording, no --previous): its region is theirs as well
        if any(s is None for s in sources):
            report.gaps.append(f"{label}: its region cannot be derived again without every recording it names")
            return
        try:
            records = [read_run(Path(s.run_dir), catalog) for s in sources if s is not None]
        except BoilerCtrlError as err:
            report.failures.append(f"{label}: a recording it names cannot be read: {err}")
            return
        _compare_data_region(report, label, model, catalog, history, records)
        return
    if not isinstance(region, dict) or region.get("rule") != REGION_RULE:
        report.failures.append(
            f"{label}: a model re-identified from {run.parent_sha256[:12]} without the record of its region's growth"
        )
        return
    if before is None or before.model is None or before.model_sha256 != run.parent_sha256:
        return  # the parent's recording is not given (a gap) or another model ran before (a failure), said above
    if any(s is None for s in sources) or not sources:
        report.gaps.append(
            f"{label}: the growth of its region cannot be decided again without every recording it names"
        )
        return
    try:
        policy = policy_of(region.get("policy"))
    except BoilerCtrlError as err:
        report.failures.append(f"{label}: {err}")
        return
    looser = _looser(policy, allowed)
    if looser:
        report.failures.append(f"{label}: its region grew under a looser policy than allowed: {looser}")
    try:
        records = [read_run(Path(s.run_dir), catalog) for s in sources if s is not None]
        evidence = recordings_evidence(before.model, records, catalog)
        if history is not None:
            proposed = _compare_data_region(report, label, model, catalog, history, records)
            if proposed is None:
                return
        else:
            proposed = proposed_region(before.model.validity, region.get("sides"), catalog)
        granted, decided = region_decision(before.model, proposed, evidence, catalog, policy)
    except BoilerCtrlError as err:
        report.failures.append(f"{label}: the re-identification decision cannot be taken again: {err}")
        return
    problems = _region_problems(model.validity, granted, decided, before.model.validity, catalog, policy)
    problems += _record_problems(region, decided)
    for problem in problems:
        report.failures.append(f"{label}: {problem}")
    if not problems:
        report.changes.append(
            f"{label}: the growth of its region decided again on {len(records)} recording"
            f"{'s' if len(records) != 1 else ''} ({decided['evidence_ticks']} ticks of evidence"
            f"{', the data region from its history' if history is not None else ''}): the same"
        )


def _looser(policy: GrowthPolicy, allowed: GrowthPolicy) -> str:
    looser = []
    if policy.max_step_fraction > allowed.max_step_fraction:
        looser.append(f"a step of {policy.max_step_fraction:g} of the span, {allowed.max_step_fraction:g} allowed")
    if policy.max_error_ratio > allowed.max_error_ratio:
        looser.append(f"an error ratio up to {policy.max_error_ratio:g}, {allowed.max_error_ratio:g} allowed")
    if policy.min_ticks < allowed.min_ticks:
        looser.append(f"{policy.min_ticks} ticks of evidence, {allowed.min_ticks} needed")
    return "; ".join(looser)


def _compare_data_region(
    report: LineageReport,
    label: str,
    model: LinearModelSet,
    catalog: Catalog,
    history: History,
    records: Sequence[Any],
) -> ValidityRegion | None:
    """The data's region from the history the model names (and the recordings), as training
    derives it; for a first model, compared with its region. None when it cannot be derived."""
    try:
        data = history.load(catalog)
        latest = model.training.get("history", {}).get("latest_rows")
        if isinstance(latest, int) and 0 < latest < len(data):  # the window train read
            data = data.select(np.arange(len(data) - latest, len(data)))
        if "resampled_from" in model.training:
            data = resample(data, catalog.tick_s)
        if records:
            data = merged_history(data, records, catalog)
        derived = data_region(
            data,
            catalog,
            model.layout,
            screening_policy_of(model.training, catalog, label),
            [r.starts_ns() for r in records],
        )
    except BoilerCtrlError as err:
        report.failures.append(f"{label}: its region cannot be derived from the history {history.path}: {err}")
        return None
    if not model.parent_sha256:
        differ = _sides_differ(model.validity, derived, catalog)
        for name, side, value, expected in differ:
            report.failures.append(
                f"{label}: {name} {side}: the model's region says {value:.6g}, its history {history.path} gives {expected:.6g}"
            )
        if not differ:
            report.changes.append(f"{label}: its region derived again from the history {history.path}: the same")
    return derived


def _ranges(region: ValidityRegion, catalog: Catalog) -> list[tuple[str, float, float]]:
    ranges = [(name, float(region.lower[i]), float(region.upper[i])) for i, name in enumerate(catalog.controllables)]
    ranges += [(f"sum of {g}", float(lo), float(hi)) for g, (lo, hi) in sorted(region.group_sums.items())]
    return ranges


def _sides_differ(have: ValidityRegion, want: ValidityRegion, catalog: Catalog) -> list[tuple[str, str, float, float]]:
    """``(range, side, have, want)`` of each side that differs (NaN for a range one lacks)."""
    wanted = {name: (lo, hi) for name, lo, hi in _ranges(want, catalog)}
    held = {name: (lo, hi) for name, lo, hi in _ranges(have, catalog)}
    differ = []
    for name in [*held, *(n for n in wanted if n not in held)]:
        got, expected = held.get(name, (math.nan, math.nan)), wanted.get(name, (math.nan, math.nan))
        span = max(abs(expected[1] - expected[0]), 1e-12)
        for k, side in enumerate(("low", "high")):
            if not abs(got[k] - expected[k]) <= REGION_TOL * span:
                differ.append((name, side, got[k], expected[k]))
    return differ


def _region_problems(
    have: ValidityRegion,
    granted: ValidityRegion,
    decided: dict[str, Any],
    previous: ValidityRegion,
    catalog: Catalog,
    policy: GrowthPolicy,
) -> list[str]:
    """Each side of the model's region against the decision, with the decision's reason and what
    the policy allows that side."""
    reasons = {(s["name"], s["side"]): s["reason"] for s in decided["sides"]}
    before = {name: (lo, hi) for name, lo, hi in _ranges(previous, catalog)}
    problems = []
    for name, side, value, expected in _sides_differ(have, granted, catalog):
        low, high = before.get(name, (math.nan, math.nan))
        why = reasons.get((name, side), "the data reach no further")
        problems.append(
            f"{name} {side}: the model's region says {value:.6g}, the re-identification decision on the recordings "
            f"gives {expected:.6g} ({why}; the parent's range was [{low:.6g}, {high:.6g}], the policy allows one "
            f"step of {policy.max_step_fraction:g} of its span, {policy.max_step_fraction * (high - low):.4g})"
        )
    return problems


SIDE_FIELDS = ("previous", "proposed", "granted", "ticks_beyond", "error_ratio", "verdict", "reason")


def _record_problems(region: dict[str, Any], decided: dict[str, Any]) -> list[str]:
    """The model's ``training.region`` record against the decision taken again."""
    problems = []
    if region.get("previous_model_sha256") != decided["previous_model_sha256"]:
        problems.append("its region record names another parent than the model in force before it")
    if region.get("evidence_ticks") != decided["evidence_ticks"]:
        problems.append(
            f"its region record counts {region.get('evidence_ticks')} ticks of evidence, the recordings hold "
            f"{decided['evidence_ticks']}"
        )
    recorded = {(str(s.get("name")), str(s.get("side"))): s for s in region.get("sides", []) if isinstance(s, dict)}
    derived = {(s["name"], s["side"]): s for s in decided["sides"]}
    for key in sorted(set(recorded) | set(derived)):
        name, side = key
        if key not in derived:
            problems.append(f"its region record lists {name} {side}, which the decision leaves where it was")
            continue
        if key not in recorded:
            problems.append(
                f"its region record leaves out {name} {side}: the decision {derived[key]['verdict']} it "
                f"({derived[key]['reason']})"
            )
            continue
        for what in SIDE_FIELDS:
            have, want = recorded[key].get(what), derived[key][what]
            if not _same(have, want):
                problems.append(
                    f"its region record says {name} {side} {what} {have!r}, the recordings give {want!r}"
                    + (f" ({derived[key]['reason']})" if what != "reason" else "")
                )
    return problems


def _same(have: Any, want: Any) -> bool:
    if isinstance(want, float) and isinstance(have, (int, float)) and not isinstance(have, bool):
        return bool(np.isclose(float(have), want, rtol=RATIO_TOL, atol=0.0))
    return bool(have == want)
