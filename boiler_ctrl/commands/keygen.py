"""``boiler-ctrl keygen --out DIR``: a key pair for signed recordings (ed25519, PEM)."""

from __future__ import annotations

import argparse
from pathlib import Path

from boiler_ctrl.io.signing import generate_keys


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    keygen = sub.add_parser(
        "keygen",
        help="make a key pair for signed recordings (run --sign-key, audit --verify-key)",
        description="Writes DIR/recording_key.pem (private: stays with the controller, mode 600) and "
        "DIR/recording_key.pub.pem (public: for whoever audits). Never overwrites a key.",
    )
    keygen.add_argument("--out", required=True, help="folder for the two key files")
    keygen.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    private, public = generate_keys(Path(args.out))
    print(f"private key {private} (keep it with the controller), public key {public} (for audits)")
    return 0
