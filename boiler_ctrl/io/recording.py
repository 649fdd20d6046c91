"""The run recorder: serialized messages into a rosbag2 directory with MCAP storage.

Messages are stored as received (CDR bytes). The model file and the configuration go in as MCAP
attachments when the recording opens, so a recording alone can be audited even if the run is
killed. Nothing reaches the file between flushes: :meth:`Recorder.flush` closes the chunk in
progress and, with a signing key, adds the signed link of the hash chain over the messages
(``io.signing``) after it, then writes both with one ``write`` call. Called once per tick, a
crash of the process loses at most the tick in flight and leaves no message unsigned (see the
README's "Signed recordings" for what a power loss can leave). ``metadata.yaml`` is written on
close, with each topic's offered QoS as rosbag2 writes it.

A write that fails (the disk full) raises :class:`RecordingWriteError` and leaves the file as a
crash would: it is cut back to the end of the last flush, nothing half-written in it; the messages
since that flush stay at hand (:attr:`Recorder.unflushed`) for the next file. A file is
made under a hidden name and takes its own only once its header and attachments are on disk, so
a recording never holds an empty or headless file.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
from collections import Counter
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Any

import yaml
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from mcap.writer import CompressionType, Writer

from boiler_ctrl.core.errors import RecordingError
from boiler_ctrl.core.topics import PLANT_FRAME, relative
from boiler_ctrl.io.mcap_scan import McapFile, ScannedMessage
from boiler_ctrl.io.msgtypes import typestore
from boiler_ctrl.io.signing import SIGNATURE_RECORD, ChainSigner

ATTACHMENT_MODEL = "model.json"
ATTACHMENT_CONFIG = "config.json"
COMPENSATOR_STATE = "compensator_state.json"  # the predictor's state, kept with the run it belongs to
RUN_FILES = ("metadata.yaml", COMPENSATOR_STATE)  # in a recording's folder beside its MCAP files
# the most the recorder holds between flushes: past it, it flushes (and signs) without waiting for
# the tick's decision, so a crash can leave no more unsigned than this and one message
STAGED_MAX_BYTES = 4 * 2**20
CHUNK_BYTES = 64 * 1024  # the writer's chunk: messages it holds before they reach the staged bytes
PARTIAL_SUFFIX = ".partial"  # a file being created: its first bytes, before it is linked into place
HASH_BLOCK = 2**20
# rosbag2's "infinite" duration in metadata.yaml (deadline, lifespan, liveliness lease)
INFINITE = {"sec": 9223372036, "nsec": 854775807}


@dataclass(frozen=True)
class OfferedQos:
    """The QoS a topic's publishers offer, as rosbag2 records it (``ros2 bag play`` offers it again:
    a transient-local topic is latched for late joiners)."""

    depth: int
    reliable: bool = True
    transient_local: bool = False

    def document(self) -> dict[str, Any]:
        """One entry of ``offered_qos_profiles`` in rosbag2's metadata version 9."""
        return {
            "history": "keep_last",
            "depth": self.depth,
            "reliability": "reliable" if self.reliable else "best_effort",
            "durability": "transient_local" if self.transient_local else "volatile",
            "deadline": dict(INFINITE),
            "lifespan": dict(INFINITE),
            "liveliness": "automatic",
            "liveliness_lease_duration": dict(INFINITE),
            "avoid_ros_namespace_conventions": False,
        }


class RecordingWriteError(RecordingError):
    """Writing failed (the disk full, a size limit): ``recording failed: <what> in <folder>``."""


def _write_error(err: OSError, run_dir: Path) -> RecordingWriteError:
    what = (err.strerror or str(err)).lower()
    return RecordingWriteError(f"recording failed: {what} in {run_dir}")


class _RecordingFile:
    """A recording's file: bytes reach the disk only at :meth:`commit`, with one ``write`` call (a
    flush's chunk and its signature together, or neither); a commit that fails is taken back to
    the end of the last one that worked (truncating frees what it took)."""

    def __init__(self, path: Path) -> None:
        self.fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
        self.pending = bytearray()
        self.durable = 0  # bytes on disk, up to the end of the last flush

    def write(self, data: bytes | bytearray | memoryview) -> int:
        self.pending += data
        return len(data)

    def tell(self) -> int:
        return self.durable + len(self.pending)

    def flush(self) -> None:
        """The MCAP writer's flush: nothing; the recorder commits."""

    def commit(self) -> None:
        data, written = bytes(self.pending), 0
        try:
            while written < len(data):
                written += os.write(self.fd, data[written:])
        except OSError:
            with contextlib.suppress(OSError):
                os.ftruncate(self.fd, self.durable)
            raise
        self.durable += written
        self.pending.clear()

    def close(self) -> None:
        try:
            self.commit()
        finally:
            self.abandon()

    def abandon(self) -> None:
        """Close without writing what is pending (after a failed flush)."""
        self.pending.clear()
        fd, self.fd = self.fd, -1
        if fd >= 0:
            with contextlib.suppress(OSError):
                os.close(fd)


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
        previous: list[FileSummary] | None = None,
        offered_qos: Mapping[str, OfferedQos] | None = None,
    ) -> None:
        """``append``: a recorder restarted after a crash, or after a write error, continues the run
        in the next file (``NAME_1.mcap``, ...); without it an existing non-empty folder is refused.
        ``signing_key``: sign the chain of messages at every flush. ``previous``: what the files
        already in the folder hold, when the caller knows (else they are read). ``offered_qos``:
        by topic (relative name), what its publishers offer, for ``metadata.yaml``. Raises
        RecordingWriteError when the file cannot be written (no file is left behind)."""
        self.run_dir = Path(run_dir)
        existing = recording_files(self.run_dir) if self.run_dir.is_dir() else []
        if existing and not append:
            raise RecordingError(f"{self.run_dir}: exists and is not empty; recordings are never overwritten")
        if append and (self.run_dir / "metadata.yaml").exists():
            raise RecordingError(f"{self.run_dir}: the recording was closed; start a new one")
        name = self.run_dir.name if not existing else f"{self.run_dir.name}_{len(existing)}"
        self.path = self.run_dir / f"{name}.mcap"
        hidden = self.run_dir / f".{name}.mcap{PARTIAL_SUFFIX}"
        try:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            hidden.unlink(missing_ok=True)  # a start that failed before this one
            self._stream: _RecordingFile | None = _RecordingFile(hidden)
        except OSError as err:
            raise _write_error(err, self.run_dir) from err
        try:
            # the data-section CRC covers every byte up to the data end, index records included
            self._writer = Writer(
                self._stream,  # type: ignore[arg-type]
                chunk_size=CHUNK_BYTES,
                compression=CompressionType.NONE,
                enable_data_crcs=True,
            )
            self._writer.start(profile="ros2", library="boiler_ctrl")
            for attachment, data in (attachments or {}).items():
                self._writer.add_attachment(log_time_ns, log_time_ns, attachment, "application/json", data)
            self._writer.flush()
            self._stream.commit()
            os.link(hidden, self.path)  # its own name only now, and never over another file
            hidden.unlink()
        except OSError as err:
            self._stream.abandon()
            self._stream = None
            hidden.unlink(missing_ok=True)
            raise _write_error(err, self.run_dir) from err
        # what the files before this one hold (a crash cut them): metadata.yaml counts the whole run
        self._previous = list(previous) if previous is not None else [_summary(p) for p in existing]
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, tuple[int, str]] = {}
        self._counts: Counter[str] = Counter()
        self._durable = FileSummary(self.path.name, Counter(), {}, 0, 0)  # what is on disk
        self._closed = False
        self._unflushed: list[tuple[str, str, int, bytes]] = []
        self._sequence = 0
        self._start_ns: int | None = None
        self._end_ns = 0
        self._signer = None if signing_key is None else ChainSigner(signing_key, attachments or {})
        self._offered_qos = dict(offered_qos or {})

    def _channel(self, topic: str, msgtype: str) -> int:
        if topic in self._channels:
            channel, known = self._channels[topic]
            if known != msgtype:
                raise RecordingError(f"{topic}: recorded as {known}, now offered as {msgtype}")
            return channel
        if msgtype not in self._schemas:
            msgdef, _ = typestore().generate_msgdef(msgtype, ros_version=2)
            self._schemas[msgtype] = self._writer.register_schema(msgtype, "ros2msg", msgdef.encode())
        qos = self._qos_of(topic)
        metadata = {"offered_qos_profiles": yaml.safe_dump(qos, sort_keys=False).strip()} if qos else {}
        channel = self._writer.register_channel(topic, "cdr", self._schemas[msgtype], metadata)
        self._channels[topic] = (channel, msgtype)
        return channel

    def _qos_of(self, topic: str) -> list[dict[str, Any]]:
        qos = self._offered_qos.get(relative(topic))
        return [qos.document()] if qos is not None else []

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
        self._unflushed.append((topic, msgtype, log_time_ns, bytes(data)))
        if self._stream is not None and self._stream.tell() - self._stream.durable > STAGED_MAX_BYTES:
            self.flush()

    @property
    def unflushed(self) -> list[tuple[str, str, int, bytes]]:
        """``(topic, type, log time, data)`` written since the last flush that reached the disk:
        after a failed one, what the next file must begin with (the tick in flight)."""
        return list(self._unflushed)

    def flush(self) -> None:
        """Write the chunk in progress and, if signing, its signature after it, in one write
        (once per tick). Raises RecordingWriteError when the disk refuses: the file is cut back to
        the last flush and takes nothing more (the recording goes on in a new Recorder, the next
        file)."""
        if self._stream is None:
            return
        try:
            self._writer.flush()
            record = self._signer.record() if self._signer is not None else None
            if record is not None:
                self._writer.add_metadata(SIGNATURE_RECORD, record)  # after the chunk it signs
            self._stream.commit()
            self._durable = self._summary_now()
            self._unflushed.clear()
        except OSError as err:
            self._stream.abandon()
            self._stream = None
            raise _write_error(err, self.run_dir) from err

    @property
    def broken(self) -> bool:
        """A write failed: nothing more goes into this file."""
        return self._stream is None and not self._closed

    @property
    def message_count(self) -> int:
        return sum(self._counts.values())

    def files(self) -> list[FileSummary]:
        """What the run's files hold on disk, this one up to its last flush (for the next file)."""
        return [*self._previous, self._durable]

    def close(self) -> None:
        """Finish the file and write ``metadata.yaml``. Raises RecordingWriteError when the disk
        refuses (the file then ends at its last flush; no metadata.yaml)."""
        if self._stream is None:
            return
        self.flush()
        stream = self._stream
        assert stream is not None
        try:
            self._writer.finish()
            stream.close()
            self._stream, self._closed = None, True
            self._durable = self._summary_now()
            self._write_metadata()
        except OSError as err:
            stream.abandon()
            self._stream = None
            raise _write_error(err, self.run_dir) from err

    def _summary_now(self) -> FileSummary:
        return FileSummary(
            self.path.name,
            Counter(self._counts),
            {topic: msgtype for topic, (_, msgtype) in self._channels.items()},
            self._start_ns or 0,
            self._end_ns,
        )

    def _write_metadata(self) -> None:
        files = self.files()
        counts = sum((f.counts for f in files), Counter[str]())
        types = {topic: msgtype for f in files for topic, msgtype in f.types.items()}
        start = min((f.start_ns for f in files if f.counts), default=0)
        duration = max(max((f.end_ns for f in files), default=0) - start, 0)
        topics = [
            {
                "message_count": counts[topic],
                "topic_metadata": {
                    "name": topic,
                    "offered_qos_profiles": self._qos_of(topic),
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
class FileSummary:
    name: str
    counts: Counter[str]  # messages per topic
    types: dict[str, str]  # topic -> message type
    start_ns: int
    end_ns: int


def _summary(path: Path) -> FileSummary:
    """What a file of the run holds (read through once, in bounded memory)."""
    counts: Counter[str] = Counter()
    types: dict[str, str] = {}
    start, end = None, 0
    for item in McapFile(path):
        if isinstance(item, ScannedMessage):
            counts[item.topic] += 1
            types[item.topic] = item.schema
            start = item.log_time_ns if start is None else min(start, item.log_time_ns)
            end = max(end, item.log_time_ns)
    return FileSummary(path.name, counts, types, start or 0, end)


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
    if any(
        isinstance(m, ScannedMessage) and relative(m.topic) == PLANT_FRAME for path in files for m in McapFile(path)
    ):
        return False
    others = [p for p in run_dir.iterdir() if p not in files and p.name not in RUN_FILES]
    if others:
        return False
    shutil.rmtree(run_dir)
    return True


def file_hashes(path: Path) -> dict[str, str]:
    """By file name, the SHA-256 of a recording's (or a bag's) MCAP files, or of one file:
    how a model names the data it learned from."""
    path = Path(path)
    files = recording_files(path) if path.is_dir() else [path]
    return {f.name: sha256_of(f) for f in files}


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        while block := handle.read(HASH_BLOCK):
            digest.update(block)
    return digest.hexdigest()
