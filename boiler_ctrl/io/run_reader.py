"""Read a controller recording back into core records (frames, predictions, solutions, decisions),
and what re-identification takes from recordings: their frames joined to the history, and the
evidence of their recorded predictions (the same for ``train`` and for the audit's lineage)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2.errors import ReaderError

from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.core.features import usable_mask
from boiler_ctrl.core.history import NS_PER_S, PlantHistory
from boiler_ctrl.core.model import LinearModelSet
from boiler_ctrl.core.reidentification import Evidence, recorded_evidence
from boiler_ctrl.io.msgtypes import typestore


def _ns(stamp: Any) -> int:
    return int(stamp.sec) * NS_PER_S + int(stamp.nanosec)


@dataclass
class RunRecord:
    """Everything the graph said, keyed by the stamp of the frame it answers."""

    frames: dict[int, np.ndarray] = field(default_factory=dict)  # plant stamp -> values (catalog order)
    predictions: dict[int, Any] = field(default_factory=dict)
    solutions: dict[int, Any] = field(default_factory=dict)
    decisions: dict[int, Any] = field(default_factory=dict)
    commands: dict[int, np.ndarray] = field(default_factory=dict)
    run_info: list[Any] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    def frame_stamps(self) -> np.ndarray:
        return np.array(sorted(self.frames), dtype=np.int64)

    def starts_ns(self) -> int:
        """The first frame's stamp (0 for a recording without frames): where it starts as a source."""
        return int(min(self.frames)) if self.frames else 0


def read_run(run_dir: Path, catalog: Catalog) -> RunRecord:
    """Read a complete recording (with ``metadata.yaml``). Raises RecordingError."""
    record = RunRecord()
    try:
        # the recording's own message definitions, so an older recording still reads
        with AnyReader([Path(run_dir)], default_typestore=typestore()) as reader:
            for conn, _, raw in reader.messages():
                topic = topics.relative(conn.topic)  # the graph's name, whatever the namespace
                record.counts[topic] = record.counts.get(topic, 0) + 1
                _store(record, catalog, topic, reader.deserialize(raw, conn.msgtype))
    except (ReaderError, AnyReaderError) as err:
        raise RecordingError(f"{run_dir}: cannot read recording: {err}") from err
    return record


def _store(record: RunRecord, catalog: Catalog, topic: str, msg: Any) -> None:
    if topic == topics.PLANT_FRAME:
        if tuple(msg.names) == catalog.names:
            record.frames[_ns(msg.header.stamp)] = np.asarray(msg.values, dtype=float)
    elif topic == topics.PREDICTION:
        record.predictions[_ns(msg.source_stamp)] = msg
    elif topic == topics.SOLUTION:
        record.solutions[_ns(msg.source_stamp)] = msg
    elif topic == topics.DECISION:
        record.decisions[_ns(msg.source_stamp)] = msg
    elif topic == topics.SETPOINT:
        record.commands[_ns(msg.source_stamp)] = np.asarray(msg.values, dtype=float)
    elif topic == topics.RUN_INFO:
        record.run_info.append(msg)


def prediction_pairs(record: RunRecord, catalog: Catalog) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Each valid recorded prediction with the usable frame one tick after it (within half a tick):
    ``gain`` (n, targets, controllables), ``offset`` (n, targets), and that frame's controllables
    ``u_next`` (n, controllables) and targets ``y_next`` (n, targets), in units."""
    u_cols, y_cols = catalog.columns(catalog.controllables), catalog.columns(catalog.targets)
    stamps = record.frame_stamps()
    tick_ns, rows = int(catalog.tick_s * NS_PER_S), []
    for stamp, msg in sorted(record.predictions.items()):
        if not msg.valid or tuple(msg.target_names) != catalog.targets:
            continue
        k = int(np.searchsorted(stamps, stamp + tick_ns - tick_ns // 2))
        if k >= stamps.size or abs(int(stamps[k]) - stamp - tick_ns) > tick_ns // 2:
            continue
        nxt = record.frames[int(stamps[k])]
        if not usable_mask(nxt[None, :], catalog)[0]:  # a trip or a bad frame is no evidence of the model
            continue
        gain = np.asarray(msg.gain, dtype=float).reshape(len(catalog.targets), len(catalog.controllables))
        rows.append((gain, np.asarray(msg.offset, dtype=float), nxt[u_cols], nxt[y_cols]))
    if not rows:
        shape = (len(catalog.targets), len(catalog.controllables))
        return np.zeros((0, *shape)), np.zeros((0, shape[0])), np.zeros((0, shape[1])), np.zeros((0, shape[0]))
    gains, offsets, u_next, y_next = (np.array(part) for part in zip(*rows, strict=True))
    return gains, offsets, u_next, y_next


def merged_history(history: PlantHistory, records: Sequence[RunRecord], catalog: Catalog) -> PlantHistory:
    """The history with every recording's frames (a stamp in both: the history's row)."""
    stamps = [history.stamps_ns, *(r.frame_stamps() for r in records)]
    values = [history.values, *(np.array([r.frames[int(t)] for t in r.frame_stamps()]) for r in records)]
    return PlantHistory.from_unsorted(
        catalog.names,
        np.concatenate(stamps),
        np.vstack([v.reshape(-1, len(catalog.names)) for v in values]),
        source=f"{history.provenance.source if history.provenance else 'history'} + {len(records)} recordings",
    )


def recordings_evidence(previous: LinearModelSet, records: Sequence[RunRecord], catalog: Catalog) -> Evidence:
    """The evidence of the recordings' predictions, in the order given, each target's error in
    units of ``previous``'s validation RMS."""
    parts = [prediction_pairs(r, catalog) for r in records]
    gain, offset, u_next, y_next = (np.concatenate([p[k] for p in parts]) for k in range(4))
    return recorded_evidence(previous, gain, offset, u_next, y_next)
