"""Install proof: two nodes exchange every boiler_ctrl_msgs type, and call the SetMode service.

Run as ``python -m boiler_ctrl.nodes.selfcheck``; exits 0 when every message came back intact.
"""

from __future__ import annotations

import sys
import time
from typing import Any

import rclpy
from boiler_ctrl_msgs.msg import (
    CommandPath,
    ModeState,
    PlantFrame,
    Prediction,
    RecorderState,
    RunInfo,
    SetpointCommand,
    Solution,
)
from boiler_ctrl_msgs.srv import SetMode
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy


def sample_messages() -> dict[str, Any]:
    """One filled message of each type, keyed by topic name."""
    frame = PlantFrame(sequence=7, names=["a", "b"], values=[1.5, -2.0], quality=[0, 2], age_s=[0.0, 432.0])
    frame.header.stamp.sec = 432
    prediction = Prediction(
        target_names=["t1"],
        controllable_names=["u1", "u2"],
        predicted=[1000.0],
        compensation=[-3.0],
        gain=[0.5, 0.25],
        offset=[990.0],
        model_sha256="ab" * 32,
        valid=True,
    )
    solution = Solution(
        names=["u1", "u2"],
        values=[10.0, 20.0],
        objective=-0.5,
        status="solved",
        status_code=1,
        iterations=25,
        solve_time_s=1e-4,
        accepted=True,
    )
    command = SetpointCommand(
        names=["u1", "u2"],
        values=[10.0, 20.0],
        mode=SetpointCommand.MODE_ON,
        reason="optimum",
        heartbeat=3,
        sequence=1_767_225_600_000_000_001,
        signature=bytes(range(64)),
    )
    info = RunInfo(
        model_sha256="cd" * 32,
        model_json="{}",
        config_sha256="ef" * 32,
        config_json="{}",
        software_version="test",
        source="dcs",
    )
    mode = ModeState(mode=SetpointCommand.MODE_HOLD, name="HOLD", reason="o2_left_pct bad for 3 reads")
    recorded = RecorderState(messages=42, recording=False, reason_code=7, reason="no space left on device")
    path = CommandPath(
        clean=False,
        reason_code=410,
        reason="dcs/out/u1: /intruder publishes there",
        command_heartbeat=3,
        command_code=501,
        command_reason="not signed",
        forwarded=2,
        refused=1,
        late=0,
    )
    return {
        "selfcheck/frame": frame,
        "selfcheck/prediction": prediction,
        "selfcheck/solution": solution,
        "selfcheck/command": command,
        "selfcheck/info": info,
        "selfcheck/mode": mode,
        "selfcheck/recorded": recorded,
        "selfcheck/command_path": path,
    }


def run_round_trip(timeout_s: float = 10.0) -> list[str]:
    """Publish every sample from one node, receive on another; return the list of problems."""
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    sender, receiver = Node("selfcheck_sender"), Node("selfcheck_receiver")
    executor = SingleThreadedExecutor()
    executor.add_node(sender)
    executor.add_node(receiver)
    samples = sample_messages()
    received: dict[str, Any] = {}
    publishers = {topic: sender.create_publisher(type(msg), topic, qos) for topic, msg in samples.items()}
    for topic, msg in samples.items():
        receiver.create_subscription(type(msg), topic, lambda m, t=topic: received.setdefault(t, m), qos)
    mode_service = receiver.create_service(
        SetMode,
        "selfcheck/set_mode",
        _answer_mode,
    )
    client = sender.create_client(SetMode, "selfcheck/set_mode")
    problems: list[str] = []
    future = None
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline and (len(received) < len(samples) or future is None or not future.done()):
            for topic, pub in publishers.items():
                if topic not in received:
                    pub.publish(samples[topic])
            if future is None and client.service_is_ready():
                future = client.call_async(
                    SetMode.Request(mode=SetpointCommand.MODE_ADVISORY, requested_by="selfcheck")
                )
            executor.spin_once(timeout_sec=0.05)
        for topic, msg in samples.items():
            if topic not in received:
                problems.append(f"{type(msg).__name__}: nothing received on {topic}")
            elif received[topic] != msg:
                problems.append(f"{type(msg).__name__}: received message differs from the one sent")
        if future is None or not future.done():
            problems.append("SetMode: no answer from the service")
        elif not future.result().accepted or future.result().mode != SetpointCommand.MODE_ADVISORY:
            problems.append("SetMode: wrong answer from the service")
    finally:
        del mode_service
        executor.shutdown()
        sender.destroy_node()
        receiver.destroy_node()
    return problems


def _answer_mode(request: SetMode.Request, response: SetMode.Response) -> SetMode.Response:
    response.accepted = True
    response.mode = request.mode
    response.message = f"mode {request.mode} for {request.requested_by}"
    return response


def main() -> int:
    rclpy.init()
    try:
        problems = run_round_trip()
    finally:
        rclpy.try_shutdown()
    for problem in problems:
        print(f"selfcheck: {problem}", file=sys.stderr)
    if not problems:
        print(f"selfcheck: {len(sample_messages())} message types and SetMode round-tripped")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
