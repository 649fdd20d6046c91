"""For tests: node processes started as a ROS engineer starts them, and services called on them.

Every wait is for a condition with a generous deadline (a busy 2-core machine starts a node
process in seconds, not milliseconds); a process that ends while it is waited for fails at once
with its log.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

DEADLINE_S = 60.0


class NodeProcess:
    """A process whose output goes to a file (a chatty node never blocks on a full pipe)."""

    def __init__(self, command: list[str], log: Path) -> None:
        self.log = log
        with log.open("w") as out:
            self.proc = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT, text=True)

    def output(self) -> str:
        return self.log.read_text()

    def check_running(self, what: str) -> None:
        assert self.proc.poll() is None, f"{what}: the process ended ({self.proc.returncode}): {self.output()[-2000:]}"

    def stop(self) -> int:
        """SIGINT (Ctrl-C), then wait; killed if it does not end in 30 s. Returns its exit code."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        try:
            return self.proc.wait(timeout=30)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            return self.proc.wait()


def node_script(node: str, *ros_args: str, log: Path) -> NodeProcess:
    """A node's console script (its ``main``), as ``ros2 run boiler_ctrl NODE --ros-args ...``."""
    return NodeProcess([sys.executable, "-m", f"boiler_ctrl.nodes.{node}", "--ros-args", *ros_args], log)


class Caller:
    """A node of the test's own, in a context of its own, that calls services of other processes."""

    def __init__(self, name: str = "test_caller") -> None:
        self.context = Context()
        rclpy.init(context=self.context)
        self.node = Node(name, context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def call(
        self, srv_type: Any, name: str, request: Any, proc: NodeProcess | None = None, resend_after_s: float = 0.0
    ) -> Any:
        """``request`` to service ``name`` once it is offered; its response. ``resend_after_s``
        (for a request that may be made twice, such as reading parameters): ask again when no
        answer came in that long. The service is offered once the server's request reader is
        matched, and its response writer may not yet have matched our reader: on a busy machine
        the first answer can be lost, and rclpy does not resend."""
        client = self.node.create_client(srv_type, name)
        try:
            deadline = time.monotonic() + DEADLINE_S
            while not client.wait_for_service(timeout_sec=0.2):
                if proc is not None:
                    proc.check_running(name)
                assert time.monotonic() < deadline, f"{name}: not offered after {DEADLINE_S:.0f} s"
            futures = [client.call_async(request)]
            resend_at = time.monotonic() + (resend_after_s or DEADLINE_S)
            while not any(f.done() for f in futures) and time.monotonic() < deadline:
                self.executor.spin_once(timeout_sec=0.1)
                if resend_after_s and time.monotonic() > resend_at:
                    futures.append(client.call_async(request))  # the earlier ones may still answer
                    resend_at = time.monotonic() + resend_after_s
            answered = [f for f in futures if f.done()]
            assert answered, f"{name}: no answer after {DEADLINE_S:.0f} s"
            return answered[0].result()
        finally:
            self.node.destroy_client(client)

    def spin_until(self, done: Any, what: str) -> None:
        deadline = time.monotonic() + DEADLINE_S
        while not done():
            assert time.monotonic() < deadline, f"{what}: not after {DEADLINE_S:.0f} s"
            self.executor.spin_once(timeout_sec=0.1)

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)
