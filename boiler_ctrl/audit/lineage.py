"""Across recordings: the models in force one after another, and whether each change is proven.

A model change is a new recording: each recording runs one model (its attachment, announced on
/controller/run_info), so the recording's first decision is when that model took effect. A model
re-identified with ``train --previous`` names its parent and the recordings it learned from, by
the SHA-256 of each of their files. Over the recordings given, in the order they ran:

* two recordings must not overlap in time (two controllers on one unit);
* a model that names a parent must follow a recording whose model is that parent;
* each recording a model names must be one of those given, byte for byte (its file hashes), must
  have run the model it says it ran, and must have ended before the model it trained took effect.

A model without a parent (first identification, a hand-made model) is listed as such. A named
recording is matched by its files' hashes, wherever it lies now: one that is not among those
given is a gap, and a failure when a recording of the same directory name is given with other
bytes. A model "takes effect" with its first decision, advisory or not; the change says whether
it commanded.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from boiler_ctrl.audit.identity import load_identity
from boiler_ctrl.audit.report import AuditReport, RunModel, exit_code_of, verdict_of
from boiler_ctrl.audit.scan import scan_recording
from boiler_ctrl.audit.ticks import Tick, group_ticks
from boiler_ctrl.core.history import iso_from_ns
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.io.recording import recording_files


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


def run_model(run_dir: Path) -> RunModel | None:
    """What one recording ran, or None when its identity cannot be read (its own audit says why)."""
    report = AuditReport(run_dir=str(run_dir))
    recording = scan_recording(report, run_dir)
    setup = load_identity(report, recording.attachments)
    return None if setup is None else run_model_of(run_dir, setup, group_ticks(recording.messages))


def run_model_of(run_dir: Path, setup: ControllerSetup, ticks: Sequence[Tick]) -> RunModel | None:
    """From a recording already scanned and grouped; None without any decision to place in time."""
    decided = [t.stamp_ns for t in ticks if t.decision is not None]
    if not decided:
        return None
    return RunModel(
        run_dir=str(run_dir),
        model_sha256=setup.model_sha256,
        first_decision_ns=min(decided),
        last_decision_ns=max(decided),
        commands=sum(t.command is not None for t in ticks),
        file_hashes=frozenset(hashlib.sha256(p.read_bytes()).hexdigest() for p in recording_files(run_dir)),
        parent_sha256=setup.model.parent_sha256,
        trained_from=tuple(setup.model.training.get("recordings", ())),
    )


def check_lineage(run_dirs: Sequence[Path], known: Mapping[str, RunModel] | None = None) -> LineageReport:
    """The lineage over ``run_dirs``; ``known``: by directory, what an audit already found (the
    others are scanned). Raises RecordingError when a directory holds no recording."""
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
    for before, after in zip(report.runs, report.runs[1:], strict=False):
        if after.first_decision_ns <= before.last_decision_ns:
            report.failures.append(f"lineage: {before.run_dir} and {after.run_dir} overlap in time")
    for k, run in enumerate(report.runs):
        _check_change(report, report.runs[k - 1] if k else None, run)
        for named in run.trained_from:
            _check_source(report, run, named)
    return report


def _check_change(report: LineageReport, before: RunModel | None, run: RunModel) -> None:
    if before is not None and before.model_sha256 == run.model_sha256:
        return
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


def _check_source(report: LineageReport, run: RunModel, named: dict[str, Any]) -> None:
    hashes = frozenset(str(h) for h in named.get("files", {}).values())
    source = next((r for r in report.runs if r.file_hashes == hashes), None)
    label = f"{run.run_dir}: trained on {named.get('run', '?')}"
    if source is None:
        same_name = [r for r in report.runs if Path(r.run_dir).name == Path(str(named.get("run", ""))).name]
        if same_name:
            report.failures.append(f"lineage: {label}, whose files are not the ones given (hashes differ)")
        else:
            report.gaps.append(f"lineage: {label}, not among the recordings given")
        return
    if sorted(named.get("models_in_force", [])) != [source.model_sha256]:
        said = ", ".join(str(m)[:12] for m in named.get("models_in_force", []))
        report.failures.append(f"lineage: {label}, said to have run {said}, it ran {source.model_sha256[:12]}")
    if source.last_decision_ns >= run.first_decision_ns:
        report.failures.append(f"lineage: {label}, which had not ended when this model took effect")
