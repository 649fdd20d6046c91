"""Where DDS discovery may go, decided before rclpy starts.

Fast DDS's default discovery multicasts out of the machine's interfaces. On a plant network that
is never wanted by accident, so an unset ``ROS_AUTOMATIC_DISCOVERY_RANGE`` becomes LOCALHOST
(said in one log line). ``--discovery`` makes the choice explicit: ``localhost``, ``subnet`` (the
ROS default, multicast on the local network) or ``static`` (this machine plus the listed peers,
``ROS_STATIC_PEERS``). A value already in the environment is respected when no choice is given.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, MutableMapping

from boiler_ctrl.core.errors import ConfigError

RANGE = "ROS_AUTOMATIC_DISCOVERY_RANGE"
PEERS = "ROS_STATIC_PEERS"
CHOICES = ("localhost", "subnet", "static")


def discovery_settings(
    env: Mapping[str, str], choice: str | None = None, peers: str = ""
) -> tuple[dict[str, str], str]:
    """(variables to set, the log line) for ``choice`` (None: the environment's, else LOCALHOST).
    Raises ConfigError for an unknown choice or ``static`` without peers."""
    if choice is None and peers:
        raise ConfigError("--peers goes with --discovery static")
    if choice is None:
        if env.get(RANGE):
            return {}, f"discovery: {RANGE}={env[RANGE]} (from the environment)"
        return {RANGE: "LOCALHOST"}, (
            f"discovery: {RANGE} was unset; using LOCALHOST (this machine only; --discovery subnet|static to reach others)"
        )
    if choice not in CHOICES:
        raise ConfigError(f"--discovery must be one of {', '.join(CHOICES)}, not {choice!r}")
    if choice == "static":
        listed = ";".join(p.strip() for p in peers.replace(",", ";").split(";") if p.strip())
        if not listed:
            raise ConfigError("--discovery static needs --peers HOST[;HOST...] (the machines to discover)")
        return {RANGE: "LOCALHOST", PEERS: listed}, f"discovery: this machine and the static peers {listed}"
    if peers:
        raise ConfigError("--peers goes with --discovery static")
    return {RANGE: choice.upper()}, f"discovery: {RANGE}={choice.upper()} (--discovery {choice})"


def apply_discovery(choice: str | None = None, peers: str = "", env: MutableMapping[str, str] | None = None) -> str:
    """Set the variables in ``env`` (default: this process's) and return the log line."""
    target = os.environ if env is None else env
    values, line = discovery_settings(target, choice, peers)
    target.update(values)
    return line
