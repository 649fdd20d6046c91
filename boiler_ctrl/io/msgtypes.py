"""rosbags typestores: ROS 2 Jazzy's types and this project's own (from their .msg text), and for a
recording the definitions it carries itself, so a file written before a message changed still
decodes as it was written."""

from __future__ import annotations

from collections.abc import Mapping
from functools import lru_cache
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.core.paths import msg_defs_dirs
from boiler_ctrl.core.topics import MSG_PACKAGE


@lru_cache(maxsize=1)
def project_types() -> dict[str, Any]:
    """The field definitions of ``boiler_ctrl_msgs``. Raises RecordingError if no .msg is found."""
    dirs = msg_defs_dirs()
    if not dirs:
        raise RecordingError("cannot find the boiler_ctrl_msgs .msg files (msg_defs/ or share/boiler_ctrl_msgs)")
    types: dict[str, Any] = {}
    for path in sorted((dirs[0] / "msg").glob("*.msg")):
        types.update(get_types_from_msg(path.read_text(encoding="utf-8"), f"{MSG_PACKAGE}/msg/{path.stem}"))
    return types


@lru_cache(maxsize=1)
def typestore() -> Any:
    """The shared typestore (Jazzy plus ``boiler_ctrl_msgs`` as this checkout defines them)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    store.register(project_types())
    return store


def typestore_for(definitions: Mapping[str, str]) -> Any:
    """A typestore that decodes with ``definitions`` (type name -> ros2msg text with its
    dependencies, as an MCAP schema holds it) and this checkout's types for anything else.

    Raises RecordingError naming a definition that does not parse.
    """
    if not definitions:
        return typestore()
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in sorted(definitions.items()):
        try:
            store.register(get_types_from_msg(text, name))
        except Exception as err:  # rosbags raises several kinds for a bad definition
            raise RecordingError(f"the recording's definition of {name} does not parse ({err})") from err
    store.register({name: fields for name, fields in project_types().items() if name not in store.fielddefs})
    return store


class StreamTypes:
    """A typestore filled as a recording is read: each definition the recording carries as it
    comes (so a file written before a message changed decodes as it was written), this checkout's
    types for a type the recording defines nowhere."""

    def __init__(self) -> None:
        self.store = get_typestore(Stores.ROS2_JAZZY)

    def define(self, name: str, text: str) -> str:
        """Register the recording's definition of ``name``; what is wrong, in words ("" when fine)."""
        try:
            self.store.register(get_types_from_msg(text, name))
        except Exception as err:  # rosbags raises several kinds for a bad or conflicting definition
            return f"the recording's definition of {name} cannot be used ({err})"
        return ""

    def decode(self, data: bytes, msgtype: str) -> Any:
        """The message; raises what rosbags raises for bytes that do not decode."""
        if msgtype not in self.store.fielddefs:
            self.store.register({n: f for n, f in project_types().items() if n not in self.store.fielddefs})
        return self.store.deserialize_cdr(data, msgtype)
