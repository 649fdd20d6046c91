"""An external plant behind a DCS, for tests: it knows nothing but the catalog and the DCS topics.

Publishes every catalog signal as std_msgs/Float64 on /dcs/in/<name> and the plant time on /clock,
applies what arrives on /dcs/out/<name>, and steps the twin when the commands came or after a
short wall timeout. Run: python dcs_plant.py TICKS SEED
"""

from __future__ import annotations

import sys
import time

import numpy as np
import rclpy
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from boiler_ctrl.catalog import load_catalog
from boiler_ctrl.history import NS_PER_S
from boiler_ctrl.twin.plant import BoilerTwin


def main() -> int:
    ticks, seed = int(sys.argv[1]), int(sys.argv[2])
    catalog = load_catalog()
    twin = BoilerTwin(catalog, ticks, seed)
    rclpy.init()
    node = Node("external_dcs_plant")
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    tags = {n: node.create_publisher(Float64, f"/dcs/in/{n}", qos) for n in catalog.names}
    clock = node.create_publisher(Clock, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    received: dict[str, float] = {}
    for name in catalog.controllables:
        node.create_subscription(Float64, f"/dcs/out/{name}", lambda m, n=name: received.__setitem__(n, m.data), qos)
    heartbeats: list[float] = []
    node.create_subscription(Float64, "/dcs/out/heartbeat", lambda m: heartbeats.append(m.data), qos)
    deadline = time.monotonic() + 20
    while tags[catalog.names[0]].get_subscription_count() == 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    command = None
    for _ in range(ticks):
        stamp, frame = twin.step(command)
        clock.publish(Clock(clock=_time(stamp)))
        received.clear()
        for name, value in zip(catalog.names, frame, strict=True):
            tags[name].publish(Float64(data=float(value)))
        wait_until = time.monotonic() + 1.0
        while len(received) < len(catalog.controllables) and time.monotonic() < wait_until:
            rclpy.spin_once(node, timeout_sec=0.01)
        command = (
            np.array([received[n] for n in catalog.controllables])
            if len(received) == len(catalog.controllables)
            else None
        )
    print(f"heartbeats {len(heartbeats)}")
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def _time(stamp_ns: int):  # type: ignore[no-untyped-def]
    from builtin_interfaces.msg import Time

    return Time(sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S)


if __name__ == "__main__":
    sys.exit(main())
