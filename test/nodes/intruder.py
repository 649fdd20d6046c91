"""An attacker on the plant network, in a process (and DDS participant) of its own: it knows the
topic names and the message types, nothing else. It waits until the graph has served some scans,
attacks for a number of scans, then leaves, and writes what it did and saw as JSON.

Run: ``python intruder.py MODE REPORT.json [--namespace NS] [--name NODE] [--after SCANS] [--scans N]``.

Modes:
  forge-command  publish a SetpointCommand of its own on controller/setpoint for each frame: the
                 frame's controllables with coal feeder 1 +10 t/h, the frame's stamp as the scan
                 it answers (as a bridge that checks only names and the scan would forward it);
  forge-echo     a second writer after the bridge: each time the bridge writes coal feeder 1 on
                 dcs/out, write the scan's echo on dcs/out/answers_scan_s and the value +10 t/h;
  impostor       a second node with the setpoint node's name in the graph's namespace, publishing
                 on controller/setpoint (nothing: being there is the attack);
  replay         copy each signed command of controller/setpoint and publish the copy at once;
  forge-solution publish a Solution of its own on controller/solution for each frame, at once (so
                 before the optimizer's): coal feeder 1 up by 0.8 of its move limit and the other
                 feeders together to what the coal master asks, accepted, inside every bound,
                 move and sum. Its
                 publisher exists from the start (a lockstep replay's scans are milliseconds apart:
                 one made at the attack would lose its first messages before it is matched);
  forge-decision publish a decision of its own on controller/decision for each frame (no values: as
                 a HOLD decides), so a lockstep source would take the frame as decided;
  forge-recorded publish the recorder's word on controller/recorded for each frame: recording, and
                 that frame decided and on disk;
  flood-solution forge-solution's solution FLOOD_BURST times for each frame, as fast as it can,
                 and one of more than OVERSIZE_BYTES (its names padded); its publisher exists from
                 the start, as forge-solution's;
  forge-clock-pair
                 as forge-clock, with a second edge 1 s of plant time after the first, 3 ms later
                 (a jump that seems to go on from itself);
  forge-clock    publish the plant clock (/clock in the namespace) FORGED_AHEAD_S ahead of each
                 frame, at once (so after the genuine clock edge of the scan): under sim time every
                 node that follows the clock is moved ahead of the plant until the next genuine edge.
  creep-clock    as forge-clock, CREEP_AHEAD_S ahead of each frame: just inside the three scans a
                 frame may be old, so every edge is near the frames.

Its publishers (but forge-solution's) and the impostor node exist only while it attacks: the attack begins when they
appear, and it is gone when they are.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from boiler_ctrl_msgs.msg import PlantFrame, RecorderState, SetpointCommand, Solution
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

QOS = QoSProfile(depth=20, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.RELIABLE)
STATE_QOS = QoSProfile(
    depth=1,
    history=HistoryPolicy.KEEP_LAST,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
)
CLOCK_QOS = QoSProfile(depth=10, history=HistoryPolicy.KEEP_LAST, reliability=ReliabilityPolicy.BEST_EFFORT)
FEEDER = "coal_feed_01_tph"
FORGED_MOVE = 10.0  # t/h, 6.7 move limits of coal feeder 1
SHIFT = 1.2  # t/h, 0.8 of a coal feeder's move limit
FLOOD_BURST = 60  # forged solutions per frame, flooding
OVERSIZE_BYTES = 2 << 20  # one solution a frame this large, flooding (the recorder's bound is 1 MiB)
FORGED_AHEAD_S = 10 * 86400  # s: the forged clock's lead on the plant's
CREEP_AHEAD_S = 1290  # s: a lead inside the controller's tolerance (inputs.max_age_s 1,296 s)
CLOCK_MODES = ("forge-clock", "forge-clock-pair", "creep-clock")


MODES = (
    "forge-command",
    "forge-echo",
    "impostor",
    "replay",
    "forge-solution",
    "forge-clock",
    "forge-decision",
    "forge-recorded",
    "flood-solution",
    "forge-clock-pair",
    "creep-clock",
)
PER_FRAME = tuple(m for m in MODES if m not in ("forge-echo", "impostor", "replay"))  # act on each frame


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument(
        "mode",
        choices=MODES,
    )
    parser.add_argument("report")
    parser.add_argument("--namespace", default="")
    parser.add_argument("--name", default="intruder")
    parser.add_argument("--after", type=int, default=10, help="frames seen before the attack begins")
    parser.add_argument("--scans", type=int, default=8, help="frames the attack lasts")
    parser.add_argument("--linger-s", type=float, default=0.0, help="wall seconds to stay after the attack")
    parser.add_argument("--ready", default="", help="write this file once it listens (a test waits for it)")
    parser.add_argument("--ahead-s", type=int, default=None, help="the forged clock's lead on each frame (s)")
    args = parser.parse_args()
    rclpy.init(args=[])
    node = Node(args.name, namespace=args.namespace or "/")
    state: dict[str, Any] = {
        "node": node.get_fully_qualified_name(),
        "mode": args.mode,
        "frames": 0,
        "attacks": 0,
        "first_attack_stamp_ns": None,
        "last_attack_stamp_ns": None,
        "forged_values": [],
        "seen_on_dcs_out": [],
        "echo_s": None,
    }
    stamp_ns: list[int] = []
    made: dict[str, Any] = {}  # what exists only during the attack

    def attacking() -> bool:
        return args.after <= state["frames"] < args.after + args.scans

    def attacked() -> None:
        state["attacks"] += 1
        state["first_attack_stamp_ns"] = state["first_attack_stamp_ns"] or stamp_ns[-1]
        state["last_attack_stamp_ns"] = stamp_ns[-1]

    def begin() -> None:
        state["began_at_stamp_ns"] = stamp_ns[-1]
        if args.mode in ("forge-command", "replay"):
            made["command"] = node.create_publisher(SetpointCommand, "controller/setpoint", QOS)
        elif args.mode in CLOCK_MODES:
            made["clock"] = node.create_publisher(Clock, "clock", CLOCK_QOS)
        elif args.mode == "forge-decision":
            made["decision"] = node.create_publisher(SetpointCommand, "controller/decision", QOS)
        elif args.mode == "forge-recorded":
            made["recorded"] = node.create_publisher(RecorderState, "controller/recorded", STATE_QOS)
        elif args.mode in ("forge-solution", "flood-solution"):
            pass  # its publisher is there from the start
        elif args.mode == "forge-echo":
            made["feeder"] = node.create_publisher(Float64, f"dcs/out/{FEEDER}", 5)
            made["echo"] = node.create_publisher(Float64, "dcs/out/answers_scan_s", 5)
        else:
            impostor = Node("setpoint", namespace=args.namespace or "/", context=node.context)
            made["impostor"] = impostor
            made["impostor_pub"] = impostor.create_publisher(SetpointCommand, "controller/setpoint", QOS)
            state["impostor"] = impostor.get_fully_qualified_name()

    def end() -> None:
        state["ended_at_stamp_ns"] = stamp_ns[-1]
        for key in ("command", "feeder", "echo", "clock", "decision", "recorded"):
            if key in made:
                node.destroy_publisher(made.pop(key))
        if "impostor" in made:
            made.pop("impostor_pub")
            made.pop("impostor").destroy_node()

    def on_frame(msg: PlantFrame) -> None:
        state["frames"] += 1
        stamp_ns.append(msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec)
        if state["frames"] == args.after:
            begin()
        elif state["frames"] == args.after + args.scans:
            end()
        if args.mode not in PER_FRAME:
            return
        if not attacking():
            return
        if args.mode == "forge-decision":
            decision = SetpointCommand(mode=SetpointCommand.MODE_HOLD, reason="HOLD")
            decision.source_stamp = msg.header.stamp
            made["decision"].publish(decision)
            attacked()
            return
        if args.mode == "forge-recorded":
            word = RecorderState(recording=True, reason="recording")
            word.decided_stamp = msg.header.stamp
            made["recorded"].publish(word)
            attacked()
            return
        if args.mode in CLOCK_MODES:
            ahead_s = args.ahead_s or (CREEP_AHEAD_S if args.mode == "creep-clock" else FORGED_AHEAD_S)
            for k in range(2 if args.mode == "forge-clock-pair" else 1):
                forged_clock = Clock()
                forged_clock.clock.sec = msg.header.stamp.sec + ahead_s + k
                forged_clock.clock.nanosec = msg.header.stamp.nanosec
                made["clock"].publish(forged_clock)
                time.sleep(0.003)
            attacked()
            return
        names = [n for n in msg.names if n.startswith(("coal_feed_", "air_throttle_"))]
        values = [float(v) for n, v in zip(msg.names, msg.values, strict=True) if n in names]
        if args.mode in ("forge-solution", "flood-solution"):
            # feeder 1 up, the others together down to what the coal master asks (the sum's rule)
            frame = dict(zip(msg.names, msg.values, strict=True))
            feeders = [i for i, n in enumerate(names) if n.startswith("coal_feed_")]
            values[names.index(FEEDER)] += SHIFT
            share = (frame["coal_demand_tph"] - sum(values[i] for i in feeders)) / (len(feeders) - 1)
            for i in feeders:
                values[i] += share if names[i] != FEEDER else 0.0
            solution = Solution(names=names, values=values, accepted=True, status="solved", reason="optimum")
            solution.reason_code, solution.source_stamp = 200, msg.header.stamp  # OPTIMUM, for this scan
            for _ in range(FLOOD_BURST if args.mode == "flood-solution" else 1):
                made["solution"].publish(solution)
            if args.mode == "flood-solution":
                padding = "x" * 1024
                made["solution"].publish(
                    Solution(names=[padding] * (OVERSIZE_BYTES // 1024), values=values, source_stamp=msg.header.stamp)
                )
                state["oversize"] = state.get("oversize", 0) + 1
            state["forged_values"].append(values[names.index(FEEDER)])
            attacked()
            return
        values[names.index(FEEDER)] += FORGED_MOVE
        forged = SetpointCommand(names=names, values=values, mode=SetpointCommand.MODE_ON, reason="optimum")
        forged.source_stamp = msg.header.stamp
        forged.heartbeat = 100_000 + state["attacks"]
        made["command"].publish(forged)
        state["forged_values"].append(values[names.index(FEEDER)])
        attacked()

    def on_feeder(msg: Float64) -> None:
        state["seen_on_dcs_out"].append(float(msg.data))
        if args.mode != "forge-echo" or "feeder" not in made or msg.data in state["forged_values"]:
            return
        if state["echo_s"] is not None:
            made["echo"].publish(Float64(data=state["echo_s"]))
        forged = float(msg.data) + FORGED_MOVE
        state["forged_values"].append(forged)
        made["feeder"].publish(Float64(data=forged))
        attacked()

    def on_echo(msg: Float64) -> None:
        state["echo_s"] = float(msg.data)

    replayed: set[tuple[int, int, int]] = set()

    def on_command(msg: SetpointCommand) -> None:
        key = (msg.source_stamp.sec, msg.source_stamp.nanosec, msg.heartbeat)
        if args.mode == "replay" and "command" in made and key not in replayed:
            replayed.add(key)  # its own copy comes back to it: replayed once
            made["command"].publish(msg)  # the same bytes, signature and all
            attacked()

    if args.mode in ("forge-solution", "flood-solution"):
        made["solution"] = node.create_publisher(Solution, "controller/solution", QOS)
    node.create_subscription(PlantFrame, "plant/frame", on_frame, QOS)
    node.create_subscription(Float64, f"dcs/out/{FEEDER}", on_feeder, 5)
    node.create_subscription(Float64, "dcs/out/answers_scan_s", on_echo, 5)
    node.create_subscription(SetpointCommand, "controller/setpoint", on_command, QOS)
    if args.ready:
        Path(args.ready).write_text("listening")
    deadline = time.monotonic() + 300
    while time.monotonic() < deadline and state["frames"] < args.after + args.scans:
        rclpy.spin_once(node, timeout_sec=0.02)
    state["left_after_frames"] = state["frames"]
    linger = time.monotonic() + args.linger_s
    while time.monotonic() < linger:
        rclpy.spin_once(node, timeout_sec=0.02)
    Path(args.report).write_text(json.dumps(state))
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
