"""Before a controller's graph starts: is another one there already?

A second graph on an occupied namespace would read the same tags and write the same commands as
the one running (seen: both stopped commanding, each taking the other's frames for repeated
stamps, and neither said why). So the launcher looks first, with a probe node in the namespace,
for nodes with the graph's names (``core.participants.GRAPH_NODES``), and refuses to start,
naming what it found. DDS discovery of a running participant took up to about 3 s here (its
announcement period), so the probe waits that long when it finds nothing.
"""

from __future__ import annotations

import time

from rclpy.node import Node

from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.participants import occupied
from boiler_ctrl.core.topics import clean_namespace

START_CHECK_S = 3.5  # wall seconds a probe listens before it takes the namespace as free
POLL_S = 0.05


def refuse_if_occupied(namespace: str, wait_s: float = START_CHECK_S) -> None:
    """Raise ConfigError naming the graph nodes found in ``namespace`` (rclpy must be initialised)."""
    ns = clean_namespace(namespace) or "/"
    probe = Node("boiler_ctrl_start_check", namespace=ns)
    try:
        deadline = time.monotonic() + wait_s
        while True:
            found = occupied(probe.get_node_names_and_namespaces(), ns)
            if found:
                raise ConfigError(
                    f"namespace {ns} is occupied: found {', '.join(found)} (another controller runs there); "
                    "stop it, or start this one with its own --namespace"
                )
            if time.monotonic() > deadline:
                return
            time.sleep(POLL_S)
    finally:
        probe.destroy_node()
