"""The run recorder: serialized messages into a rosbag2 directory with MCAP storage.

Messages are stored as received (CDR bytes). The model file and the configuration go in as MCAP
attachments when the recording opens, so a recording alone can be audited even if the run is
killed. :meth:`Recorder.flush` closes the chunk in progress; called once per tick, an abrupt kill
loses at most the tick in flight. ``metadata.yaml`` is written on close.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import yaml
from mcap.writer import CompressionType, Writer

from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.io.msgtypes import typestore

ATTACHMENT_MODEL = "model.json"
ATTACHMENT_CONFIG = "config.json"


class Recorder:
    """Context manager; ``close`` is idempotent. Raises RecordingError when the folder is unusable."""

    def __init__(
        self, run_dir: Path, attachments: dict[str, bytes] | None = None, log_time_ns: int = 0, *, append: bool = False
    ) -> None:
        """``append``: a recorder restarted after a crash continues the run in the next file
        (``NAME_1.mcap``, ...); without it an existing non-empty folder is refused."""
        self.run_dir = Path(run_dir)
        existing = recording_files(self.run_dir) if self.run_dir.is_dir() else []
        if existing and not append:
            raise RecordingError(f"{self.run_dir}: exists and is not empty; recordings are never overwritten")
        if append and (self.run_dir / "metadata.yaml").exists():
            raise RecordingError(f"{self.run_dir}: the recording was closed; start a new one")
        self.previous_files = [p.name for p in existing]
        name = self.run_dir.name if not existing else f"{self.run_dir.name}_{len(existing)}"
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self.path = self.run_dir / f"{name}.mcap"
            self._stream: IO[bytes] | None = self.path.open("xb")
        except OSError as err:
            raise RecordingError(f"{self.run_dir}: cannot record here: {err.strerror or err}") from err
        self._writer = Writer(self._stream, chunk_size=64 * 1024, compression=CompressionType.NONE)
        self._writer.start(profile="ros2", library="boiler_ctrl")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._counts: Counter[str] = Counter()
        self._sequence = 0
        self._start_ns: int | None = None
        self._end_ns = 0
        for name, data in (attachments or {}).items():
            self._writer.add_attachment(log_time_ns, log_time_ns, name, "application/json", data)
        self._writer.flush()

    def _channel(self, topic: str, msgtype: str) -> int:
        if topic in self._channels:
            channel, known = self._channels[topic]
            if known != msgtype:
                raise RecordingError(f"{topic}: recorded as {known}, now offered as {msgtype}")
            return channel
        if msgtype not in self._schemas:
            msgdef, _ = typestore().generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = self._writer.register_schema(msgtype, "ros2msg", msgdef.encode())
        channel = self._writer.register_channel(topic, "cdr", self._schemas[msgtype], {})
        self._channels[topic] = (channel, msgtype)
        return channel

    def write(self, topic: str, msgtype: str, log_time_ns: int, data: bytes) -> None:
        if self._stream is None:
            raise RecordingError(f"{self.run_dir}: recorder is closed")
        channel = self._channel(topic, msgtype)
        self._writer.add_message(channel, log_time_ns, bytes(data), log_time_ns, self._sequence)
        self._sequence += 1
        self._counts[topic] += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)

    def flush(self) -> None:
        """Write the chunk in progress to disk (once per tick)."""
        if self._stream is not None:
            self._writer.flush()

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def close(self) -> None:
        if self._stream is None:
            return
        self._writer.finish()
        self._stream.close()
        self._stream = None
        self._write_metadata()

    def _write_metadata(self) -> None:
        start = self._start_ns or 0
        duration = max(self._end_ns - start, 0)
        topics = [
            {
                "message_count": self._counts[topic],
                "topic_metadata": {
                    "name": topic,
                    "offered_qos_profiles": [],
                    "serialization_format": "cdr",
                    "type": msgtype,
                    "type_description_hash": typestore().hash_rihs01(msgtype),
                },
            }
            for topic, (_, msgtype) in self._channels.items()
        ]
        info: dict[str, Any] = {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": self.message_count,
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [*self.previous_files, self.path.name],
            "files": [
                *(
                    {
                        "path": name,
                        "starting_time": {"nanoseconds_since_epoch": start},
                        "duration": {"nanoseconds": 0},
                        "message_count": 0,
                    }
                    for name in self.previous_files
                ),
                {
                    "path": self.path.name,
                    "starting_time": {"nanoseconds_since_epoch": start},
                    "duration": {"nanoseconds": duration},
                    "message_count": self.message_count,
                },
            ],
            "custom_data": {"recorder": "boiler_ctrl"},
            "ros_distro": "jazzy",
        }
        (self.run_dir / "metadata.yaml").write_text(
            yaml.safe_dump({"rosbag2_bagfile_information": info}, sort_keys=False)
        )

    def __enter__(self) -> Recorder:
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self.close()


def recording_files(run_dir: Path) -> list[Path]:
    """The MCAP files of a run in the order they were written (NAME.mcap, NAME_1.mcap, ...)."""

    def index(path: Path) -> int:
        suffix = path.stem.removeprefix(Path(run_dir).name)
        return int(suffix[1:]) if suffix.startswith("_") and suffix[1:].isdigit() else 0

    return sorted(Path(run_dir).glob("*.mcap"), key=index)


def run_attachments(
    model_text: str, config_document: dict[str, Any], catalog_document: dict[str, Any]
) -> dict[str, bytes]:
    """What a recording must carry to be audited alone: the model file as it was, and the config."""
    return {
        ATTACHMENT_MODEL: model_text.encode("utf-8"),
        ATTACHMENT_CONFIG: json.dumps(
            {"controller": config_document, "catalog": catalog_document}, sort_keys=True
        ).encode(),
    }
