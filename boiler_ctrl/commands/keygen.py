"""``boiler-ctrl keygen --out DIR [--commands]``: a key pair (ed25519, PEM) for signed recordings, or
for signed commands."""

from __future__ import annotations

import argparse
from pathlib import Path

from boiler_ctrl.io.command_keys import make_command_keys
from boiler_ctrl.io.signing import generate_keys


def add_parser(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    keygen = sub.add_parser(
        "keygen",
        help="make a key pair for signed recordings (run --sign-key, audit --verify-key) or commands (--commands)",
        description="Writes DIR/recording_key.pem (private: stays with the controller, mode 600) and "
        "DIR/recording_key.pub.pem (public: for whoever audits); with --commands DIR/command_key.pem (private: "
        "the controller's key: its setpoint node signs every command with it, its predictor and optimizer their "
        "predictions and solutions, run --command-key) and DIR/command_key.pub.pem (public: "
        "the DCS bridge and the DCS side check every command with it). Never overwrites a key.",
    )
    keygen.add_argument("--out", required=True, help="folder for the two key files")
    keygen.add_argument("--commands", action="store_true", help="a pair for signing commands, not recordings")
    keygen.set_defaults(handler=handle)


def handle(args: argparse.Namespace) -> int:
    if args.commands:
        private, public = make_command_keys(Path(args.out))
        print(
            f"private key {private} (keep it with the controller: run --command-key), public key {public} "
            "(for the DCS bridge and the DCS side)"
        )
        return 0
    private, public = generate_keys(Path(args.out))
    print(f"private key {private} (keep it with the controller), public key {public} (for audits)")
    return 0
