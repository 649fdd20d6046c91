"""Plant history as a rosbag2 directory (MCAP storage), one PlantFrame per tick."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import StoragePlugin, Writer
from rosbags.rosbag2.errors import ReaderError, WriterError

from boiler_ctrl.core.assembly import TagQuality
from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import DataError, RecordingError
from boiler_ctrl.core.history import NS_PER_S, PlantHistory
from boiler_ctrl.core.names import name_list
from boiler_ctrl.core.topics import PLANT_FRAME, PLANT_FRAME_TYPE, relative
from boiler_ctrl.io.msgtypes import typestore
from boiler_ctrl.io.staging import complete_or_nothing


def frame_message(names: list[str], stamp_ns: int, sequence: int, values: np.ndarray) -> object:
    """A rosbags PlantFrame message (history: every signal good and fresh)."""
    store = typestore()
    frame_cls = store.types[PLANT_FRAME_TYPE]
    header = store.types["std_msgs/msg/Header"](
        stamp=store.types["builtin_interfaces/msg/Time"](sec=stamp_ns // NS_PER_S, nanosec=stamp_ns % NS_PER_S),
        frame_id="plant",
    )
    return frame_cls(
        header=header,
        sequence=sequence,
        names=names,
        values=np.ascontiguousarray(values, dtype=np.float64),
        quality=np.full(len(names), TagQuality.GOOD, dtype=np.uint8),
        age_s=np.zeros(len(names)),
    )


def write_history_bag(out: Path, history: PlantHistory, progress: Callable[[int], None] | None = None) -> Path:
    """Write ``history`` as a rosbag2 directory at ``out`` (must not exist). Returns ``out``.

    Raises RecordingError when the directory cannot be written; nothing is left at ``out`` then.
    """
    store = typestore()
    names = list(history.names)
    with complete_or_nothing(Path(out)) as scratch:
        try:
            with Writer(scratch, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
                conn = writer.add_connection("/" + PLANT_FRAME, PLANT_FRAME_TYPE, typestore=store)
                for i, stamp_ns in enumerate(history.stamps_ns.tolist()):
                    msg = frame_message(names, stamp_ns, i, history.values[i])
                    writer.write(conn, stamp_ns, store.serialize_cdr(msg, PLANT_FRAME_TYPE))
                    if progress is not None:
                        progress(1)
        except (WriterError, OSError) as err:
            raise RecordingError(f"{out}: cannot write bag: {err}") from err
    return Path(out)


def read_history_bag(path: Path, catalog: Catalog, topic: str = PLANT_FRAME) -> PlantHistory:
    """Read the PlantFrame messages of a rosbag2 directory into a catalog-ordered history.

    Frames are reordered by stamp; a frame whose names differ from the catalog's is refused.
    Raises DataError naming the bag and the problem.
    """
    stamps: list[int] = []
    rows: list[np.ndarray] = []
    try:
        # the bag's own message definitions: a bag written before a message changed still reads
        with AnyReader([Path(path)], default_typestore=typestore()) as reader:
            conns = [c for c in reader.connections if relative(c.topic) == relative(topic)]  # any namespace
            if not conns:
                raise DataError(f"{path}: no {topic} topic in the bag")
            for conn, _, raw in reader.messages(connections=conns):
                msg: Any = reader.deserialize(raw, conn.msgtype)
                if tuple(msg.names) != catalog.names:
                    missing = sorted(set(catalog.names) - set(msg.names))
                    raise DataError(
                        f"{path}: frame {len(rows)} does not carry the catalog's signals in order "
                        f"(missing {name_list(missing)})"
                    )
                stamps.append(msg.header.stamp.sec * NS_PER_S + msg.header.stamp.nanosec)
                rows.append(np.asarray(msg.values, dtype=np.float64))
    except (ReaderError, AnyReaderError) as err:
        raise DataError(f"{path}: cannot read bag: {err}") from err
    if not rows:
        raise DataError(f"{path}: the bag holds no plant frames")
    return PlantHistory.from_unsorted(catalog.names, np.asarray(stamps), np.vstack(rows))
