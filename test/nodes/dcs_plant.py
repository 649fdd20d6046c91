"""An external plant behind a DCS, for tests: it knows nothing but its signals and the DCS topics.

Publishes every signal as std_msgs/Float64 on its input tag and the plant time on /clock, applies
what arrives on the output tags, and steps the plant when all commands came or after a short wall
timeout (then base control keeps the plant for that tick).

Run: ``python dcs_plant.py TICKS SEED`` for the twin on the default tags /dcs/in/<name> and
/dcs/out/<name>, or ``python dcs_plant.py TICKS SEED TAG_MAP.yaml`` for the plant of
``test/foreign_plant.py`` on the tags the map names. Prints one JSON line: ticks commanded,
heartbeats seen, and the mean spread of the zone temperatures after SETTLE_TICKS.
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import rclpy
import yaml
from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64

from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.history import NS_PER_S
from boiler_ctrl.twin.plant import BoilerTwin

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))  # the checkout, for test.foreign_plant

from test import foreign_plant

SETTLE_TICKS = foreign_plant.SETTLE_TICKS
Step = Callable[[np.ndarray | None], tuple[int, np.ndarray]]


def serve(
    step: Step, names: list[str], controllables: list[str], zones: list[int], tags: dict, ticks: int
) -> dict[str, float]:
    """Drive ``step`` for ``ticks`` ticks over the DCS tags; see the module docstring."""
    rclpy.init()
    node = Node("external_dcs_plant")
    qos = QoSProfile(depth=5, reliability=ReliabilityPolicy.RELIABLE)
    publishers = {n: node.create_publisher(Float64, tags["in"][n], qos) for n in names}
    clock = node.create_publisher(Clock, "/clock", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
    received: dict[str, float] = {}
    for name in controllables:
        node.create_subscription(Float64, tags["out"][name], lambda m, n=name: received.__setitem__(n, m.data), qos)
    heartbeats: list[float] = []
    node.create_subscription(Float64, tags["heartbeat"], lambda m: heartbeats.append(m.data), qos)
    deadline = time.monotonic() + 20
    while publishers[names[0]].get_subscription_count() == 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    command, commanded, spreads = None, 0, []
    for _ in range(ticks):
        stamp, frame = step(command)
        spreads.append(float(np.std(frame[zones])))
        clock.publish(Clock(clock=_time(stamp)))
        received.clear()
        for name, value in zip(names, frame, strict=True):
            publishers[name].publish(Float64(data=float(value)))
        wait_until = time.monotonic() + 1.0
        while len(received) < len(controllables) and time.monotonic() < wait_until:
            rclpy.spin_once(node, timeout_sec=0.01)
        command = np.array([received[n] for n in controllables]) if len(received) == len(controllables) else None
        commanded += command is not None
    node.destroy_node()
    rclpy.try_shutdown()
    return {
        "commanded": commanded,
        "heartbeats": len(heartbeats),
        "zone_spread_after_settling": float(np.mean(spreads[SETTLE_TICKS:])),
    }


def main() -> int:
    ticks, seed = int(sys.argv[1]), int(sys.argv[2])
    if len(sys.argv) > 3:
        plant = foreign_plant.ForeignPlant(seed)
        names = foreign_plant.names()
        controllables = foreign_plant.MILLS + foreign_plant.DAMPERS
        zones = [names.index(z) for z in foreign_plant.ZONES]
        result = serve(plant.step, names, controllables, zones, yaml.safe_load(Path(sys.argv[3]).read_text()), ticks)
    else:
        catalog = load_catalog()
        twin = BoilerTwin(catalog, ticks, seed)
        tags = {
            "in": {n: f"/dcs/in/{n}" for n in catalog.names},
            "out": {n: f"/dcs/out/{n}" for n in catalog.controllables},
            "heartbeat": "/dcs/out/heartbeat",
        }
        zones = list(catalog.columns(catalog.groups["zone_temperatures"].members))
        result = serve(twin.step, list(catalog.names), list(catalog.controllables), zones, tags, ticks)
    print(json.dumps(result))
    return 0


def _time(stamp_ns: int):  # type: ignore[no-untyped-def]
    from builtin_interfaces.msg import Time

    return Time(sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S)


if __name__ == "__main__":
    sys.exit(main())
