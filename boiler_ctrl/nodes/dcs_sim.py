"""A plant behind a DCS, in a process of its own: the twin (or any plant with a ``step``) served
tag by tag on ``std_msgs/Float64`` topics, the way a DCS side does it, with the timing faults real
DCS sides have. For tests, the ``bench dcs`` campaign and commissioning practice.

Each scan: step the plant (applying the command taken in the previous scan's window, or base
control), publish the plant time on /clock, then every input tag once, in a random order with a
random delay before each (``trickle_ms``), then wait up to ``command_window_s`` wall seconds for
every output tag. It never waits for a subscriber: a tag published before the controller's
subscription has matched is lost, as on a real network. A command the DCS takes is held for
``heartbeat_timeout_scans`` scans without a new one, then base control takes over.

Faults: start after ``start_delay_s`` (or once the controller subscribed to every input tag), or
mid-scan (the first scan's first tags lost); ``drop`` input tags for some scans; ``late`` scans, for
which the DCS does not wait for a command at all; ``lag_scans``, applying commands that many scans
late (what the plant saw with the old bridge, for audit fixtures).

Atomic (``atomic``): the DCS takes each command whole from ``dcs/out/command`` (the signed
SetpointCommand) instead of pairing the tag topics, and with a public key (``command_key``) takes
only a command signed by the controller for this namespace, each once and in order
(``core.command_auth``), answering the scan it is in. (Pairing tags is fragile: a DCS side that
tagged each value with the last echo its executor had seen refused good commands, because rclpy
ran the value callbacks before the echo's in the same wait set.)

The report (JSON) holds, per scan, the plant's stamp, the controllables' read-back before the
scan's command was applied, the command applied (or none) and whether it answered that scan:
every output tag arrived after the scan's last input tag, and the echoed source stamp (when the
bridge sends one) is the scan's stamp; atomic, how many commands were verified and refused.

Run: ``python -m boiler_ctrl.nodes.dcs_sim --ticks N --seed S --report FILE [--namespace NS] [--atomic
[--command-key PUB.pem]] [options]``.
"""

from __future__ import annotations

import argparse
import json
import random
import sys
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from boiler_ctrl_msgs.msg import SetpointCommand
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.command_auth import CommandVerifier
from boiler_ctrl.core.tagmap import TagMap, load_tag_map
from boiler_ctrl.io.command_keys import load_verify_key
from boiler_ctrl.nodes.common import CLOCK_QOS, TAG_QOS
from boiler_ctrl.nodes.convert import stamp_ns, time_msg

Step = Callable[[np.ndarray | None], tuple[int, np.ndarray]]


@dataclass(frozen=True)
class DcsTiming:
    """How the DCS side behaves (wall seconds unless named otherwise)."""

    trickle_ms: float = 2.0  # largest random delay before each input tag
    command_window_s: float = 1.0
    start_delay_s: float = 0.0
    heartbeat_timeout_scans: int = 2
    drop: tuple[tuple[str, int, int], ...] = ()  # (tag name, first scan, scans)
    late: tuple[int, ...] = ()  # scans for which the DCS does not wait for a command
    lag_scans: int = 0
    wait_for_controller: bool = False  # start once every input tag has a subscriber
    join_mid_scan: bool = False  # the first scan loses its first tags, as a late subscriber would
    seed: int = 0
    atomic: bool = False  # take each command whole from dcs/out/command, not from the tag topics
    namespace: str = ""

    def dropped(self, name: str, scan: int) -> bool:
        return any(n == name and start <= scan < start + count for n, start, count in self.drop)


@dataclass
class _Outputs:
    """What arrived on the output tags during one scan's window."""

    values: dict[str, float] = field(default_factory=dict)
    first_arrival: float = float("inf")
    echo_stamp_ns: int | None = None
    heartbeats: int = 0


def serve(
    step: Step,
    names: Sequence[str],
    controllables: Sequence[str],
    tags: TagMap,
    ticks: int,
    timing: DcsTiming,
    command_key: Ed25519PublicKey | None = None,
) -> dict[str, Any]:
    """Serve ``ticks`` scans of ``step`` over the DCS tags; returns the report (see the module docstring)."""
    rng = random.Random(timing.seed)
    # Ctrl-C as an exception here, not rclpy's handler shutting the context under the loop
    rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
    node = Node("dcs_sim", namespace=timing.namespace or "/")
    publishers = {n: node.create_publisher(Float64, tags.inputs[n], TAG_QOS) for n in names}
    clock = node.create_publisher(Clock, topics.CLOCK, CLOCK_QOS)
    outputs = _Outputs()

    def on_output(name: str, value: float) -> None:
        outputs.values[name] = value
        outputs.first_arrival = min(outputs.first_arrival, time.monotonic())

    def on_echo(value: float) -> None:
        outputs.echo_stamp_ns = round(value * 1e9)

    verifier = CommandVerifier(command_key, node.get_namespace()) if command_key is not None else None
    atomic: dict[str, Any] = {"verified": 0, "refused": 0, "reasons": []}
    scan_stamp = [0]

    def on_command(msg: SetpointCommand) -> None:
        """A command whole: checked, then taken as one if it answers the scan the DCS is in."""
        answers = stamp_ns(msg.source_stamp)
        if verifier is not None:
            verdict = verifier.verify(
                tuple(msg.names),
                tuple(msg.values),
                answers,
                msg.heartbeat,
                msg.mode,
                msg.sequence,
                bytes(msg.signature),
            )
            if not verdict.ok:
                atomic["refused"] += 1
                atomic["reasons"].append(f"{verdict.code.name}: {verdict.detail}")
                return
            atomic["verified"] += 1
        if tuple(msg.names) != tuple(controllables) or answers != scan_stamp[0]:
            return
        outputs.values.update(zip(controllables, (float(v) for v in msg.values), strict=True))
        outputs.first_arrival = min(outputs.first_arrival, time.monotonic())
        outputs.echo_stamp_ns, outputs.heartbeats = answers, outputs.heartbeats + 1

    if timing.atomic:
        node.create_subscription(SetpointCommand, tags.command, on_command, TAG_QOS)
    else:
        for name in controllables:
            node.create_subscription(Float64, tags.outputs[name], lambda m, n=name: on_output(n, m.data), TAG_QOS)
        node.create_subscription(
            Float64, tags.heartbeat, lambda _m: setattr(outputs, "heartbeats", outputs.heartbeats + 1), TAG_QOS
        )
        node.create_subscription(Float64, tags.answers, lambda m: on_echo(m.data), TAG_QOS)
    u_index = [list(names).index(n) for n in controllables]
    scans: list[dict[str, Any]] = []
    pending: deque[np.ndarray | None] = deque([None] * timing.lag_scans)
    held, since_command, heartbeats = None, timing.heartbeat_timeout_scans, 0
    spin_until(node, time.monotonic() + timing.start_delay_s)
    while timing.wait_for_controller and not all(p.get_subscription_count() for p in publishers.values()):
        rclpy.spin_once(node, timeout_sec=0.05)
    command: np.ndarray | None = None
    interrupted = False
    try:
        for scan in range(ticks):
            pending.append(command)
            taken = pending.popleft()
            if taken is not None:
                held, since_command = taken, 0
            elif since_command >= timing.heartbeat_timeout_scans:
                held = None
            applied = held
            before = None if not scans else scans[-1]["frame"]
            stamp, frame = step(applied)
            since_command += 1
            scans.append(
                {
                    "stamp_ns": int(stamp),
                    "readback_before": None if before is None else [before[i] for i in u_index],
                    "applied": None if applied is None else [float(v) for v in applied],
                    "frame": [float(v) for v in frame],
                }
            )
            outputs.values.clear()
            outputs.first_arrival, outputs.echo_stamp_ns = float("inf"), None
            heartbeats += outputs.heartbeats
            outputs.heartbeats = 0
            scan_stamp[0] = int(stamp)
            clock.publish(Clock(clock=time_msg(stamp)))
            order = list(range(len(names)))
            rng.shuffle(order)
            if scan == 0 and timing.join_mid_scan:
                order = order[rng.randrange(1, len(order)) :]
            for i in order:
                spin_until(node, time.monotonic() + rng.uniform(0.0, timing.trickle_ms) / 1e3)
                if not timing.dropped(names[i], scan):
                    publishers[names[i]].publish(Float64(data=float(frame[i])))
            scan_published = time.monotonic()
            window = 0.0 if scan in timing.late else timing.command_window_s
            deadline = time.monotonic() + window
            # a bridge that says which scan each command answers (a whole command always does)
            echoed = timing.atomic or node.count_publishers(tags.answers) > 0
            while time.monotonic() < deadline and (
                len(outputs.values) < len(controllables) or (echoed and outputs.echo_stamp_ns is None)
            ):
                rclpy.spin_once(node, timeout_sec=0.005)
            command = None
            if len(outputs.values) == len(controllables):
                command = np.array([outputs.values[n] for n in controllables])
                echo = outputs.echo_stamp_ns
                # the echo is Float64 seconds: near 1.8e9 s a float64 holds microseconds, not nanoseconds
                if echo is not None and abs(echo - stamp) >= 1_000_000:
                    # a command in flight when this scan began answers the scan before: a DCS that
                    # reads the echo refuses it (the bridge cannot, it had not seen this scan yet)
                    scans[-1]["command_refused_stale"] = int(echo)
                    command = None
                else:
                    answers = outputs.first_arrival >= scan_published
                    scans[-1]["command_answers_scan"] = bool(answers)
                    scans[-1]["echo_stamp_ns"] = echo
    except KeyboardInterrupt:  # Ctrl-C: stop serving, report the scans served
        interrupted = True
    heartbeats += outputs.heartbeats
    node.destroy_node()
    rclpy.try_shutdown()
    return {
        "ticks": len(scans) if interrupted else ticks,
        "interrupted": interrupted,
        "heartbeats": heartbeats,
        "names": list(names),
        "controllables": list(controllables),
        "scans": scans,
        "atomic": atomic if timing.atomic else None,
    }


def spin_until(node: Node, deadline: float) -> None:
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            return
        rclpy.spin_once(node, timeout_sec=min(left, 0.005))


def applied_moves(report: dict[str, Any], max_move: np.ndarray) -> np.ndarray:
    """Per scan a supervisory command was applied: the largest |applied - read-back before| over
    the controllables, in move limits. The invariant: never above 1."""
    moves = [
        float(np.max(np.abs(np.array(s["applied"]) - np.array(s["readback_before"])) / max_move))
        for s in report["scans"]
        if s["applied"] is not None and s["readback_before"] is not None
    ]
    return np.array(moves)


def _parse(argv: Sequence[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="dcs_sim", description=__doc__.split("\n\n")[0].replace("\n", " "))
    parser.add_argument("--ticks", type=int, required=True, help="scans to serve, then end")
    parser.add_argument("--seed", type=int, default=1, help="twin disturbance seed (and the DCS's own timing)")
    parser.add_argument("--catalog", help="catalog YAML (default: config/signals.yaml)")
    parser.add_argument("--tag-map", help="tag map YAML (default: /dcs/in/<signal>, /dcs/out/<signal>)")
    parser.add_argument(
        "--trickle-ms",
        type=float,
        default=DcsTiming.trickle_ms,
        help="the longest random delay before each input tag, ms (default %(default)s)",
    )
    parser.add_argument(
        "--command-window-s",
        type=float,
        default=DcsTiming.command_window_s,
        help="wall seconds a scan waits for the command (default %(default)s)",
    )
    parser.add_argument("--start-delay-s", type=float, default=0.0, help="wall seconds before the first scan")
    parser.add_argument("--drop", action="append", default=[], help="TAG:FIRST_SCAN:SCANS (repeatable)")
    parser.add_argument(
        "--late", type=int, action="append", default=[], help="a scan without a command window (repeatable)"
    )
    parser.add_argument("--lag-scans", type=int, default=0, help="apply each command this many scans late")
    parser.add_argument(
        "--wait-for-controller", action="store_true", help="begin once the controller subscribed to every input tag"
    )
    parser.add_argument(
        "--join-mid-scan", action="store_true", help="lose the first scan's first tags (a controller joining mid-scan)"
    )
    parser.add_argument("--namespace", default="", help="the unit's ROS namespace (its tags and clock under it)")
    parser.add_argument("--atomic", action="store_true", help="take each command whole from dcs/out/command")
    parser.add_argument("--command-key", help="public command key (PEM): take only commands signed with it")
    parser.add_argument("--report", required=True, help="JSON report to write")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    from boiler_ctrl.twin.plant import BoilerTwin

    args = _parse(argv)
    catalog = load_catalog(args.catalog)
    tags = load_tag_map(args.tag_map or "", catalog.names, catalog.controllables)
    drops = tuple((name, int(start), int(count)) for name, start, count in (d.split(":") for d in args.drop))
    timing = DcsTiming(
        trickle_ms=args.trickle_ms,
        command_window_s=args.command_window_s,
        start_delay_s=args.start_delay_s,
        drop=drops,
        late=tuple(args.late),
        lag_scans=args.lag_scans,
        wait_for_controller=args.wait_for_controller,
        join_mid_scan=args.join_mid_scan,
        seed=args.seed,
        atomic=args.atomic,
        namespace=args.namespace,
    )
    key = load_verify_key(args.command_key) if args.command_key else None
    twin = BoilerTwin(catalog, args.ticks, args.seed)
    report = serve(twin.step, catalog.names, catalog.controllables, tags, args.ticks, timing, key)
    Path(args.report).write_text(json.dumps(report))
    return 0


if __name__ == "__main__":
    sys.exit(main())
