"""``boiler-ctrl audit RUN_DIR...``: re-decide and check every tick of each recording, from the
recording alone; with several, also the lineage of the models they ran."""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

from boiler_ctrl.audit import audit_run, write_html
from boiler_ctrl.audit.lineage import History, check_lineage
from boiler_ctrl.audit.report import RunModel
from boiler_ctrl.commands.common import add_csv_format, csv_format_of
from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.core.reidentification import GrowthPolicy
from boiler_ctrl.io.signing import load_public_key
from boiler_ctrl.io.source import load_history


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    audit = sub.add_parser(
        "audit",
        help="re-decide and check every tick of a recording, from the recording alone",
        description="Exit status: 0 verified, 3 verified with gaps (cut off, missing ticks, restarts), 4 failed. "
        "Every recorded prediction and solution is checked against the key the predictor announced: a forger's "
        "that the controller refused (its word is recorded) is listed as a forgery and leaves the verdict as it "
        "is; one altered in the recording fails. "
        "With several recordings of one unit, each is audited and the models they ran are checked as a lineage: "
        "when each took effect, that a re-identified model follows its parent, and that the recordings it learned "
        "from are the ones given, byte for byte, and ended before it took effect, and that its region is what the "
        "re-identification decision on them gives (under a growth policy no looser than allowed). The worst "
        "status is returned.",
    )
    audit.add_argument("run_dir", nargs="+", help="recording directory (rosbag2 with MCAP; metadata.yaml optional)")
    audit.add_argument("--json", help="write the report as JSON here")
    audit.add_argument("--html", help="write the report with pictures as HTML here")
    audit.add_argument(
        "--verify-key", help="public key (PEM) of a signed recording: every message must be the signed one"
    )
    lineage = audit.add_argument_group(
        "lineage", "what a model change may be: the models' regions are decided again from the recordings given"
    )
    lineage.add_argument(
        "--history",
        action="append",
        default=[],
        help="a plant history (bag directory or historian CSV) a model was trained from (matched by its hash): "
        "the model's data region is derived again from it (also with one recording)",
    )
    lineage.add_argument(
        "--max-region-step",
        type=float,
        default=GrowthPolicy.max_step_fraction,
        help="the largest step allowed (default %(default)s)",
    )
    lineage.add_argument(
        "--max-error-ratio",
        type=float,
        default=GrowthPolicy.max_error_ratio,
        help="the largest error ratio allowed (default %(default)s)",
    )
    lineage.add_argument(
        "--min-evidence-ticks",
        type=int,
        default=GrowthPolicy.min_ticks,
        help="the fewest evidence ticks allowed (default %(default)s)",
    )
    add_csv_format(audit)
    audit.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    key = load_public_key(args.verify_key) if args.verify_key else None
    if len(args.run_dir) > 1 and args.html:
        raise ConfigError("--html takes one recording")
    documents, codes = [], []
    known: dict[str, RunModel] = {}  # what each audit found, so the lineage reads no file again
    for run_dir in args.run_dir:
        report = audit_run(Path(run_dir), key)
        doc = report.document()
        print(f"{run_dir}: {report.verdict} ({report.ticks} ticks, {report.commands} commands; {report.ending})")
        print(f"  recording signature: {report.signature}")
        print(f"  links: {report.links}")
        print(f"  plant side: {_plant_side(report.plant_side)}")
        _print_findings(doc, ("failures", "gaps", "mode_changes", "restarts", "forgeries"))
        run = report.run_model
        if run is not None and run.parent_sha256 and len(args.run_dir) == 1 and not args.history:
            print(
                f"  model re-identified from {run.parent_sha256[:12]} on {len(run.trained_from)} named "
                "recordings: audit it with them to check its lineage"
            )
        if run is not None:
            known[str(Path(run_dir))] = run
        documents.append(doc)
        codes.append(report.exit_code)
        if args.html:
            write_html(report, Path(args.html))
            print(f"{args.html}: the report with pictures")
    out: dict[str, Any] = documents[0]
    if len(args.run_dir) > 1 or args.history:
        allowed = GrowthPolicy(args.max_region_step, args.max_error_ratio, args.min_evidence_ticks)
        histories = [_history(Path(h), args) for h in args.history]
        lineage = check_lineage([Path(r) for r in args.run_dir], known, allowed=allowed, histories=histories)
        print(f"model lineage over {len(args.run_dir)} recordings: {lineage.verdict}")
        lineage_doc = lineage.document()
        _print_findings(lineage_doc, ("changes", "failures", "gaps"))
        out = {"recordings": documents, "lineage": lineage_doc}
        codes.append(lineage.exit_code)
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=2) + "\n")
        print(f"{args.json}: the report as JSON")
    return max(codes)


def _plant_side(side: dict[str, Any]) -> str:
    """The plant side's counts in one line."""
    if not side.get("checked"):
        return str(side.get("why", "not checked"))
    return (
        f"{side['commands_checked']} commands checked at the plant: {side['followed']} followed, "
        f"{side.get('unexplained', 0)} not followed beyond the fuel master, {side['lagging']} applied late, "
        f"{side.get('not_forwarded', 0)} not forwarded by the bridge; largest move {side['largest_move_moves']:.3g} "
        f"move limits ({side['moves_over_limit']} over one)"
    )


def _history(path: Path, args: argparse.Namespace) -> History:
    """A history as ``train --bag/--csv`` reads it (a CSV with the format options given)."""

    def load(catalog: Catalog) -> PlantHistory:
        if path.is_dir():
            return load_history(catalog, bag=path)
        return load_history(catalog, csv=path, csv_format=csv_format_of(args, catalog))

    if not path.exists():
        raise ConfigError(f"--history {path}: no such bag directory or CSV file")
    return History(path, load)


def _print_findings(doc: dict[str, Any], labels: tuple[str, ...]) -> None:
    for label in labels:
        singular = f"{label[:-3]}y" if label.endswith("ies") else label[:-1]
        for item in doc[label][:10]:
            print(f"  {singular}: {item}")
        if len(doc[label]) > 10:
            print(f"  ... {len(doc[label]) - 10} more {label}")
