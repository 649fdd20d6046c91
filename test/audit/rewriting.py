"""Altering a recording the way a tamperer would: message by message, through the project's own
recorder, so every hash, count and index is consistent except what was altered."""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np
from mcap.writer import CompressionType, Writer

from boiler_ctrl.core import topics
from boiler_ctrl.core.hashing import sha256_json
from boiler_ctrl.io.mcap_scan import ScannedMessage, scan_mcap
from boiler_ctrl.io.msgtypes import typestore
from boiler_ctrl.io.recording import ATTACHMENT_CONFIG, ATTACHMENT_MODEL, Recorder

Messages = list[ScannedMessage]


def rewrite(
    src: Path,
    dst: Path,
    messages: Callable[[Messages], Messages] = lambda m: m,
    attachments: Callable[[dict[str, bytes]], None] = lambda a: None,
    keep_metadata: bool = False,
) -> Path:
    """Copy a recording through the project's own recorder, altered; a fresh metadata.yaml unless
    ``keep_metadata`` (the original's, as someone who edits only the MCAP leaves it)."""
    scan = scan_mcap(next(src.glob("*.mcap")))
    found = dict(scan.attachments)
    attachments(found)
    with Recorder(dst, found) as recorder:
        for m in messages(list(scan.messages)):
            recorder.write(m.topic, m.schema, m.log_time_ns, m.data)
    if keep_metadata:
        shutil.copy(src / "metadata.yaml", dst / "metadata.yaml")
    return dst


def split(
    src: Path, dst: Path, at_frame: int, messages: Callable[[Messages], Messages] = lambda m: m, cut: bool = True
) -> Path:
    """A recorder restart emulated: the messages before frame ``at_frame`` in ``NAME.mcap``, cut
    by a crash (its summary half written, no metadata.yaml), the rest in ``NAME_1.mcap`` as the
    restarted recorder writes it (``messages`` alters the whole sequence first). Without ``cut``
    the first file is closed properly: what a forger who splits a recording writes."""
    scan = scan_mcap(next(src.glob("*.mcap")))
    found = dict(scan.attachments)
    altered = messages(list(scan.messages))
    frames = [i for i, m in enumerate(altered) if topics.relative(m.topic) == topics.PLANT_FRAME]
    for part, append in ((altered[: frames[at_frame]], False), (altered[frames[at_frame] :], True)):
        with Recorder(dst, found, append=append) as recorder:
            for m in part:
                recorder.write(m.topic, m.schema, m.log_time_ns, m.data)
        if not append:
            (dst / "metadata.yaml").unlink()
        if not append and cut:
            first = next(dst.glob("*.mcap"))
            data = first.read_bytes()
            first.write_bytes(data[: (scan_mcap(first).end_offset + len(data)) // 2])
    return dst


def write_mcap(
    path: Path,
    attachments: dict[str, bytes],
    records: Iterable[tuple[str, str, str, int, bytes]],
    compression: CompressionType = CompressionType.NONE,
    library: str = "boiler_ctrl tests",
) -> None:
    """An MCAP written with the mcap library directly (not the project's recorder): ``records``
    are (topic, schema name, message definition text, log time ns, CDR bytes)."""
    with path.open("wb") as stream:
        writer = Writer(stream, compression=compression)
        writer.start(profile="ros2", library=library)
        for name, data in attachments.items():
            writer.add_attachment(0, 0, name, "application/json", data)
        schemas: dict[str, int] = {}
        channels: dict[str, int] = {}
        for i, (topic, schema, definition, log_time_ns, data) in enumerate(records):
            if schema not in schemas:
                schemas[schema] = writer.register_schema(schema, "ros2msg", definition.encode())
            if topic not in channels:
                channels[topic] = writer.register_channel(topic, "cdr", schemas[schema])
            writer.add_message(channels[topic], log_time_ns, data, log_time_ns, i)
        writer.finish()


def edit(topic: str, nth: int, change: Callable[[Any], None]) -> Callable[[Messages], Messages]:
    """Change the ``nth`` message of ``topic`` (decoded, changed, encoded again)."""

    def transform(messages: Messages) -> Messages:
        store = typestore()
        index = [i for i, m in enumerate(messages) if topics.relative(m.topic) == topic][nth]
        m = messages[index]
        msg = store.deserialize_cdr(m.data, m.schema)
        change(msg)
        messages[index] = ScannedMessage(m.topic, m.schema, m.log_time_ns, store.serialize_cdr(msg, m.schema), 0)
        return messages

    return transform


def unkeyed(then: Callable[[Messages], Messages]) -> Callable[[Messages], Messages]:
    """A recording whose links were never signed (the link key taken out of every run_info: what
    a forger of an unsigned recording can do), then ``then``: what re-derivation alone catches."""

    def transform(messages: Messages) -> Messages:
        count = sum(1 for m in messages if topics.relative(m.topic) == topics.RUN_INFO)
        for nth in range(count):
            messages = edit(topics.RUN_INFO, nth, lambda m: setattr(m, "link_public_key", np.zeros(0, np.uint8)))(
                messages
            )
        return then(messages)

    return transform


def unsigned_links(messages: Messages) -> Messages:
    """Every prediction's and solution's signature emptied and the key's announcement taken out:
    a recording made to look like a graph run without a key."""
    for topic in (topics.PREDICTION, topics.SOLUTION):
        count = sum(1 for m in messages if topics.relative(m.topic) == topic)
        for nth in range(count):
            messages = edit(topic, nth, lambda m: setattr(m, "signature", np.zeros(0, np.uint8)))(messages)
    return unkeyed(lambda m: m)(messages)


def drop(topic: str, which: Callable[[int], bool]) -> Callable[[Messages], Messages]:
    def transform(messages: Messages) -> Messages:
        n = iter(range(len(messages)))
        return [m for m in messages if topics.relative(m.topic) != topic or not which(next(n))]

    return transform


def duplicate(topic: str, nth: int) -> Callable[[Messages], Messages]:
    def transform(messages: Messages) -> Messages:
        index = [i for i, m in enumerate(messages) if topics.relative(m.topic) == topic][nth]
        return [*messages[: index + 1], messages[index], *messages[index + 1 :]]

    return transform


def swap(topic: str, nth: int) -> Callable[[Messages], Messages]:
    def transform(messages: Messages) -> Messages:
        a, b = [i for i, m in enumerate(messages) if topics.relative(m.topic) == topic][nth : nth + 2]
        messages[a], messages[b] = messages[b], messages[a]
        return messages

    return transform


def values(change: Callable[[np.ndarray], None], field: str = "values") -> Callable[[Any], None]:
    """Change a float array field of a message (decoded arrays are read-only: change a copy)."""

    def apply(msg: Any) -> None:
        array = np.array(getattr(msg, field), dtype=float)
        change(array)
        setattr(msg, field, array)

    return apply


def set_item(i: int, value: float) -> Callable[[np.ndarray], None]:
    return lambda a: a.__setitem__(i, value)


def add(i: int, value: float) -> Callable[[np.ndarray], None]:
    return lambda a: a.__setitem__(i, a[i] + value)


def config(change: Callable[[dict[str, Any]], None]) -> Callable[[dict[str, bytes]], None]:
    def apply(found: dict[str, bytes]) -> None:
        document = json.loads(found[ATTACHMENT_CONFIG])
        change(document)
        found[ATTACHMENT_CONFIG] = json.dumps(document, sort_keys=True).encode()

    return apply


def model(change: Callable[[dict[str, Any]], None], rehash: bool) -> Callable[[dict[str, bytes]], None]:
    def apply(found: dict[str, bytes]) -> None:
        document = json.loads(found[ATTACHMENT_MODEL])
        change(document)
        if rehash:
            document.pop("sha256")
            document["sha256"] = sha256_json(document)
        found[ATTACHMENT_MODEL] = json.dumps(document).encode()

    return apply


def widen_bounds(catalog: dict[str, Any]) -> None:
    for signal in catalog["signals"]:
        if "bounds" in signal:
            signal["bounds"] = [signal["valid"][0], signal["valid"][1]]


def forge_command(nth: int) -> Callable[[Messages], Messages]:
    """Move the nth command and its solution 0.2 of a move limit from the optimum, consistently,
    with the objective the forged values give: what a forger with the software would write."""

    def transform(messages: Messages) -> Messages:
        store = typestore()
        commands = [i for i, m in enumerate(messages) if topics.relative(m.topic) == topics.SETPOINT]
        command = store.deserialize_cdr(messages[commands[nth]].data, messages[commands[nth]].schema)
        stamp = (command.source_stamp.sec, command.source_stamp.nanosec)
        forged = np.array(command.values, dtype=float)
        forged[12] += 0.2 * 5.0  # air_throttle_01_pct, limit 5
        forged[13] -= 0.2 * 5.0  # keeps the throttle sum
        for i, m in enumerate(messages):
            if topics.relative(m.topic) in (topics.SETPOINT, topics.SOLUTION, topics.DECISION):
                msg = store.deserialize_cdr(m.data, m.schema)
                if (msg.source_stamp.sec, msg.source_stamp.nanosec) == stamp and len(msg.values):
                    msg.values = forged
                    messages[i] = ScannedMessage(
                        m.topic, m.schema, m.log_time_ns, store.serialize_cdr(msg, m.schema), 0
                    )
        return messages

    return transform
