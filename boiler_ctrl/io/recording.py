"""The run recorder: serialized messages into a rosbag2 directory with MCAP storage.

Messages are stored as received (CDR bytes). The model file and the configuration go in as MCAP
attachments when the recording opens, so a recording alone can be audited even if the run is
killed. :meth:`Recorder.flush` closes the chunk in progress; called once per tick, an abrupt kill
loses at most the tick in flight. ``metadata.yaml`` is written on close. With a signing key, every
flush also writes a signed link of the hash chain over the messages (``io.signing``).
"""

from __future__ import annotations

import json
import shutil
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO, Any

import yaml
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from mcap.writer import CompressionType, Writer

from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.core.topics import PLANT_FRAME, relative
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import typestore
from boiler_ctrl.io.signing import SIGNATURE_RECORD, ChainSigner

ATTACHMENT_MODEL = "model.json"
ATTACHMENT_CONFIG = "config.json"


class Recorder:
    """Context manager; ``close`` is idempotent. Raises RecordingError when the folder is unusable."""

    def __init__(
        self,
        run_dir: Path,
        attachments: dict[str, bytes] | None = None,
        log_time_ns: int = 0,
        *,
        append: bool = False,
        signing_key: Ed25519PrivateKey | None = None,
    ) -> None:
        """``append``: a recorder restarted after a crash continues the run in the next file
        (``NAME_1.mcap``, ...); without it an existing non-empty folder is refused.
        ``signing_key``: sign the chain of messages at every flush."""
        self.run_dir = Path(run_dir)
        existing = recording_files(self.run_dir) if self.run_dir.is_dir() else []
        if existing and not append:
            raise RecordingError(f"{self.run_dir}: exists and is not empty; recordings are never overwritten")
        if append and (self.run_dir / "metadata.yaml").exists():
            raise RecordingError(f"{self.run_dir}: the recording was closed; start a new one")
        # what the files before this one hold (a crash cut them): metadata.yaml counts the whole run
        self._previous = [_summary(p) for p in existing]
        name = self.run_dir.name if not existing else f"{self.run_dir.name}_{len(existing)}"
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            self.path = self.run_dir / f"{name}.mcap"
            self._stream: IO[bytes] | None = self.path.open("xb")
        except OSError as err:
            raise RecordingError(f"{self.run_dir}: cannot record here: {err.strerror or err}") from err
        # the data-section CRC covers every byte up to the data end, index records included
        self._writer = Writer(
            self._stream, chunk_size=64 * 1024, compression=CompressionType.NONE, enable_data_crcs=True
        )
        self._writer.start(profile="ros2", library="boiler_ctrl")
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._counts: Counter[str] = Counter()
        self._sequence = 0
        self._start_ns: int | None = None
        self._end_ns = 0
        for name, data in (attachments or {}).items():
            self._writer.add_attachment(log_time_ns, log_time_ns, name, "application/json", data)
        self._signer = None if signing_key is None else ChainSigner(signing_key, attachments or {})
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
        if self._signer is not None:
            self._signer.add(topic, msgtype, log_time_ns, bytes(data))
        self._sequence += 1
        self._counts[topic] += 1
        self._start_ns = log_time_ns if self._start_ns is None else min(self._start_ns, log_time_ns)
        self._end_ns = max(self._end_ns, log_time_ns)

    def flush(self) -> None:
        """Write the chunk in progress to disk (once per tick), then its signature if signing."""
        if self._stream is None:
            return
        self._writer.flush()
        record = self._signer.record() if self._signer is not None else None
        if record is not None:
            self._writer.add_metadata(SIGNATURE_RECORD, record)  # after the chunk it signs
            self._writer.flush()

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def close(self) -> None:
        if self._stream is None:
            return
        self.flush()
        self._writer.finish()
        self._stream.close()
        self._stream = None
        self._write_metadata()

    def _write_metadata(self) -> None:
        own = _FileSummary(
            self.path.name,
            self._counts,
            {topic: msgtype for topic, (_, msgtype) in self._channels.items()},
            self._start_ns or 0,
            self._end_ns,
        )
        files = [*self._previous, own]
        counts = sum((f.counts for f in files), Counter[str]())
        types = {topic: msgtype for f in files for topic, msgtype in f.types.items()}
        start = min((f.start_ns for f in files if f.counts), default=0)
        duration = max(max((f.end_ns for f in files), default=0) - start, 0)
        topics = [
            {
                "message_count": counts[topic],
                "topic_metadata": {
                    "name": topic,
                    "offered_qos_profiles": [],
                    "serialization_format": "cdr",
                    "type": msgtype,
                    "type_description_hash": typestore().hash_rihs01(msgtype),
                },
            }
            for topic, msgtype in types.items()
        ]
        info: dict[str, Any] = {
            "version": 9,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": duration},
            "starting_time": {"nanoseconds_since_epoch": start},
            "message_count": sum(counts.values()),
            "topics_with_message_count": topics,
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f.name for f in files],
            "files": [
                {
                    "path": f.name,
                    "starting_time": {"nanoseconds_since_epoch": f.start_ns},
                    "duration": {"nanoseconds": max(f.end_ns - f.start_ns, 0)},
                    "message_count": sum(f.counts.values()),
                }
                for f in files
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


@dataclass(frozen=True)
class _FileSummary:
    name: str
    counts: Counter[str]  # messages per topic
    types: dict[str, str]  # topic -> message type
    start_ns: int
    end_ns: int


def _summary(path: Path) -> _FileSummary:
    messages = scan_mcap(path).messages
    times = [m.log_time_ns for m in messages]
    return _FileSummary(
        path.name,
        Counter(m.topic for m in messages),
        {m.topic: m.schema for m in messages},
        min(times, default=0),
        max(times, default=0),
    )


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


def discard_unused_recording(run_dir: Path) -> bool:
    """Remove a recording folder that holds no plant frame (a start that failed), so that the next
    start may use the name; a recording with any tick in it is never touched. True when removed."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        return False
    files = recording_files(run_dir)
    if any(relative(m.topic) == PLANT_FRAME for path in files for m in scan_mcap(path).messages):
        return False
    others = [p for p in run_dir.iterdir() if p not in files and p.name != "metadata.yaml"]
    if others:
        return False
    shutil.rmtree(run_dir)
    return True
