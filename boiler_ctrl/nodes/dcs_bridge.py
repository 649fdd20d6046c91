"""DCS bridge: plant tags as ``std_msgs/Float64`` topics in, commands as Float64 topics out.

Each catalog signal arrives on its own topic (default ``/dcs/in/<signal>``). A frame is assembled
once every tag has a fresh value since the last frame, or after ``frame_timeout_s`` with the tags
that did not refresh flagged STALE (held at their last value) or MISSING (never seen: NaN). Each
commanded controllable leaves on ``/dcs/out/<signal>`` and the heartbeat on ``/dcs/out/heartbeat``.
A YAML tag map can rename any topic: ``{in: {signal: topic}, out: {signal: topic}, heartbeat: topic}``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from boiler_ctrl_msgs.msg import PlantFrame, SetpointCommand
from rclpy.node import Node
from std_msgs.msg import Float64

from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.nodes.common import TAG_QOS, TICK_QOS, declare, now_ns, run
from boiler_ctrl.nodes.convert import frame_to_msg

DEFAULT_IN, DEFAULT_OUT = "/dcs/in/", "/dcs/out/"


def load_tag_map(
    path: str, signals: tuple[str, ...], controllables: tuple[str, ...]
) -> tuple[dict[str, str], dict[str, str], str]:
    """Topic per incoming signal, per outgoing controllable, and the heartbeat topic. Raises ConfigError."""
    mapping: dict[str, Any] = {}
    if path:
        try:
            mapping = yaml.safe_load(Path(path).read_text(encoding="utf-8")) or {}
        except (OSError, yaml.YAMLError) as err:
            raise ConfigError(f"{path}: cannot read tag map: {err}") from err
        if not isinstance(mapping, dict):
            raise ConfigError(f"{path}: a tag map is a mapping with 'in', 'out' and 'heartbeat'")
    incoming, outgoing = mapping.get("in") or {}, mapping.get("out") or {}
    for key, names, table in (("in", signals, incoming), ("out", controllables, outgoing)):
        unknown = sorted(set(table) - set(names))
        if unknown:
            raise ConfigError(
                f"{path}: '{key}' names signals that are not {'catalog signals' if key == 'in' else 'controllables'}: {unknown}"
            )
    return (
        {n: str(incoming.get(n, DEFAULT_IN + n)) for n in signals},
        {n: str(outgoing.get(n, DEFAULT_OUT + n)) for n in controllables},
        str(mapping.get("heartbeat", DEFAULT_OUT + "heartbeat")),
    )


class DcsBridgeNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("dcs_bridge", **kwargs)
        self.catalog = load_catalog(
            declare(self, "catalog", "", "signal catalog YAML (empty: config/signals.yaml)") or None
        )
        tag_map = declare(self, "tag_map", "", "YAML tag map renaming DCS topics (empty: defaults)")
        self.timeout_ns = int(
            declare(
                self,
                "frame_timeout_s",
                600.0,
                "assemble a frame with stale tags after this long",
                low=0.001,
                high=86400.0,
            )
            * 1e9
        )
        incoming, outgoing, heartbeat = load_tag_map(tag_map, self.catalog.names, self.catalog.controllables)
        n = len(self.catalog.names)
        self.values = np.full(n, np.nan)
        self.fresh = np.zeros(n, dtype=bool)
        self.seen = np.zeros(n, dtype=bool)
        self.last_frame_ns = now_ns(self)
        self.sequence = 0
        self.frame_pub = self.create_publisher(PlantFrame, topics.PLANT_FRAME, TICK_QOS)
        for i, name in enumerate(self.catalog.names):
            self.create_subscription(Float64, incoming[name], lambda msg, k=i: self._on_tag(k, msg.data), TAG_QOS)
        self.out_pubs = [self.create_publisher(Float64, outgoing[name], TAG_QOS) for name in self.catalog.controllables]
        self.heartbeat_pub = self.create_publisher(Float64, heartbeat, TAG_QOS)
        self.create_subscription(SetpointCommand, topics.SETPOINT, self._on_command, TICK_QOS)
        self.create_timer(min(self.timeout_ns / 1e9 / 4, 1.0), self._on_timer)

    def _on_tag(self, index: int, value: float) -> None:
        self.values[index] = value
        self.fresh[index] = self.seen[index] = True
        if self.fresh.all():
            self._emit()

    def _on_timer(self) -> None:
        if self.fresh.any() and now_ns(self) - self.last_frame_ns >= self.timeout_ns:
            self._emit()

    def _emit(self) -> None:
        quality = np.where(
            self.fresh,
            PlantFrame.QUALITY_GOOD,
            np.where(self.seen, PlantFrame.QUALITY_STALE, PlantFrame.QUALITY_MISSING),
        )
        stamp = now_ns(self)
        self.frame_pub.publish(frame_to_msg(self.catalog, stamp, self.sequence, self.values, quality))
        self.sequence += 1
        self.last_frame_ns = stamp
        self.fresh[:] = False

    def _on_command(self, msg: SetpointCommand) -> None:
        if tuple(msg.names) != self.catalog.controllables or len(msg.values) != len(msg.names):
            self.get_logger().error("command names do not match the catalog's controllables; not forwarded")
            return
        for pub, value in zip(self.out_pubs, msg.values, strict=True):
            pub.publish(Float64(data=float(value)))
        self.heartbeat_pub.publish(Float64(data=float(msg.heartbeat)))


def main(args: list[str] | None = None) -> int:
    return run(DcsBridgeNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
