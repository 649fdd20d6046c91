"""A rosbags typestore that knows ROS 2 Jazzy's types and this project's own, from their .msg text."""

from __future__ import annotations

from functools import lru_cache
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.core.paths import msg_defs_dirs
from boiler_ctrl.core.topics import MSG_PACKAGE


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The shared typestore (Jazzy plus ``boiler_ctrl_msgs``). Raises RecordingError if no .msg found."""
    dirs = msg_defs_dirs()
    if not dirs:
        raise RecordingError("cannot find the boiler_ctrl_msgs .msg files (msg_defs/ or share/boiler_ctrl_msgs)")
    store = get_typestore(Stores.ROS2_JAZZY)
    types: dict[str, Any] = {}
    for path in sorted((dirs[0] / "msg").glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(encoding="utf-8"), f"{MSG_PACKAGE}/msg/{path.stem}"))
    store.register(types)
    return store
