"""A recording made before the messages changed still audits: it is decoded with the definitions
it carries, not with today's. Here a genuine recording is written again in the format of the
first release (PlantFrame without ``age_s``, RunInfo without ``source`` and ``catalog_sha256``,
the mode as a ``std_msgs/String``), from frozen copies of those definitions, and with predictions
and solutions as they were before links were signed."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import yaml
from rosbags.typesys import Stores, get_types_from_msg, get_typestore

from boiler_ctrl.audit import audit_run
from boiler_ctrl.core import topics
from boiler_ctrl.core.paths import msg_defs_dirs
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.msgtypes import project_types, typestore
from test.audit.rewriting import write_mcap

OLD_DEFINITIONS = {
    topics.PLANT_FRAME_TYPE: """std_msgs/Header header
uint64 sequence
string[] names
float64[] values
uint8[] quality
uint8 QUALITY_GOOD = 0
uint8 QUALITY_STALE = 1
uint8 QUALITY_BAD = 2
uint8 QUALITY_MISSING = 3
""",
    topics.RUN_INFO_TYPE: """std_msgs/Header header
string model_sha256
string model_json
string config_sha256
string config_json
string software_version
""",
}
STRING = "std_msgs/msg/String"


def _unsigned(name: str) -> str:
    """A link message as it was before links were signed: today's definition without ``signature``."""
    text = (msg_defs_dirs()[0] / "msg" / f"{name}.msg").read_text()
    return "\n".join(line for line in text.splitlines() if not line.startswith("uint8[] signature")) + "\n"


OLD_DEFINITIONS[topics.PREDICTION_TYPE] = _unsigned("Prediction")
OLD_DEFINITIONS[topics.SOLUTION_TYPE] = _unsigned("Solution")


def _old_store() -> Any:
    store = get_typestore(Stores.ROS2_JAZZY)
    for name, text in OLD_DEFINITIONS.items():
        store.register(get_types_from_msg(text, name))
    store.register({n: f for n, f in project_types().items() if n not in store.fielddefs})
    return store


def _to_old(topic: str, schema: str, msg: Any, old: Any) -> tuple[str, Any]:
    if topic == topics.MODE:
        return STRING, old.types[STRING](data=msg.name)
    if schema in OLD_DEFINITIONS:
        cls = old.types[schema]
        fields = [name for name, _ in old.fielddefs[schema][1]]
        return schema, cls(**{name: getattr(msg, name) for name in fields})
    return schema, msg


def test_a_recording_in_the_first_format_still_verifies(genuine, tmp_path):
    now, old = typestore(), _old_store()
    scan = scan_mcap(next(genuine.glob("*.mcap")))
    run = tmp_path / "run"
    run.mkdir()

    def in_old_format(m):  # type: ignore[no-untyped-def]
        schema, msg = _to_old(topics.relative(m.topic), m.schema, now.deserialize_cdr(m.data, m.schema), old)
        definition = old.generate_msgdef(schema, ros_version=2)[0]
        return m.topic, schema, definition, m.log_time_ns, old.serialize_cdr(msg, schema)

    records = (in_old_format(m) for m in scan.messages)
    write_mcap(run / "run.mcap", scan.attachments, records, library="boiler_ctrl 0.1.0")
    metadata = yaml.safe_load((genuine / "metadata.yaml").read_text())
    for entry in metadata["rosbag2_bagfile_information"]["topics_with_message_count"]:
        if entry["topic_metadata"]["name"] == topics.MODE:
            entry["topic_metadata"]["type"] = STRING
    (run / "metadata.yaml").write_text(yaml.safe_dump(metadata))
    assert "age_s" not in scan_mcap(run / "run.mcap").definitions[topics.PLANT_FRAME_TYPE]
    report = audit_run(Path(run))
    assert report.verdict == "VERIFIED", (report.failures[:3], report.gaps[:3])
    assert report.links == "recorded before links were signed"
    assert report.ticks == 120
