"""``boiler-ctrl audit RUN_DIR``: re-decide and check every tick of a recording, from the recording alone."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from boiler_ctrl.audit import audit_run, write_html
from boiler_ctrl.io.signing import load_public_key


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    audit = sub.add_parser(
        "audit",
        help="re-decide and check every tick of a recording, from the recording alone",
        description="Exit status: 0 verified, 3 verified with gaps (cut off, missing ticks, restarts), 4 failed.",
    )
    audit.add_argument("run_dir", help="recording directory (rosbag2 with MCAP; metadata.yaml optional)")
    audit.add_argument("--json", help="write the report as JSON here")
    audit.add_argument("--html", help="write the report with pictures as HTML here")
    audit.add_argument(
        "--verify-key", help="public key (PEM) of a signed recording: every message must be the signed one"
    )
    audit.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    key = load_public_key(args.verify_key) if args.verify_key else None
    report = audit_run(Path(args.run_dir), key)
    doc = report.document()
    print(f"{args.run_dir}: {report.verdict} ({report.ticks} ticks, {report.commands} commands; {report.ending})")
    print(f"  signature: {report.signature}")
    for label in ("failures", "gaps", "mode_changes", "restarts"):
        for item in doc[label][:10]:
            print(f"  {label[:-1]}: {item}")
        if len(doc[label]) > 10:
            print(f"  ... {len(doc[label]) - 10} more {label}")
    if args.json:
        Path(args.json).write_text(json.dumps(doc, indent=2) + "\n")
    if args.html:
        write_html(report, Path(args.html))
    return report.exit_code
