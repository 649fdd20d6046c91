"""Step 2, identity: the catalog, configuration and model the run used, from its attachments, and
whether they are what the running controller announced on /controller/run_info.

Two records of each, written apart: the recorder attaches the files it loaded when the recording
opens, the predictor announces the hash and the whole text of the files it loaded. Each of the
three (catalog, configuration, model) must be the same in both: editing an attachment, or its
hash, or both, fails; only a consistent rewrite of attachments and every announcement goes
unseen, which is what signed recordings are for.
"""

from __future__ import annotations

from collections.abc import Sequence

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.audit.scan import RecordedMessage
from boiler_ctrl.core import topics
from boiler_ctrl.core.documents import parse_json
from boiler_ctrl.core.errors import BoilerCtrlError, RecordingError
from boiler_ctrl.core.model import model_from_json_text
from boiler_ctrl.core.setup import ControllerSetup, setup_from_documents
from boiler_ctrl.io.recording import ATTACHMENT_CONFIG, ATTACHMENT_MODEL


def load_identity(report: AuditReport, attachments: dict[str, bytes]) -> ControllerSetup | None:
    """The controller's setup from the attachments; None (with the failure in ``report``) when
    they do not hold."""
    missing = [name for name in (ATTACHMENT_MODEL, ATTACHMENT_CONFIG) if name not in attachments]
    if missing:
        report.failures.append(f"integrity: the recording has no {' and no '.join(missing)} attachment")
        return None
    try:
        documents = parse_json(
            attachments[ATTACHMENT_CONFIG].decode(), "recording configuration attachment", RecordingError
        )
        return setup_from_documents(attachments[ATTACHMENT_MODEL].decode(), documents, "recording")
    except (BoilerCtrlError, UnicodeDecodeError) as err:
        report.failures.append(f"integrity: {err}")
        return None


def announced_source(messages: Sequence[RecordedMessage]) -> str:
    """What fed the graph (sim, bag, csv, dcs) as the controller announced it; empty when not said."""
    return next((str(getattr(m.msg, "source", "")) for m in messages if m.topic == topics.RUN_INFO), "")


def check_announcements(report: AuditReport, messages: Sequence[RecordedMessage], setup: ControllerSetup) -> None:
    """Every run_info must announce exactly the attached model, configuration and catalog."""
    infos = [m.msg for m in messages if m.topic == topics.RUN_INFO]
    if not infos:
        report.failures.append("integrity: no /controller/run_info in the recording; the model in force is unknown")
    attached = {"model": setup.model_sha256, "configuration": setup.config_sha256, "catalog": setup.catalog_sha256}
    for i, info in enumerate(infos):
        announced = {
            "model": info.model_sha256,
            "configuration": info.config_sha256,
            "catalog": getattr(info, "catalog_sha256", "") or attached["catalog"],  # older recordings: see below
        }
        try:
            texts = parse_json(info.config_json, f"run_info {i}", RecordingError)
            announced_model = model_from_json_text(info.model_json, f"run_info {i} model").sha256
        except BoilerCtrlError as err:
            report.failures.append(f"integrity: {err}")
            continue
        if texts != setup.documents:
            which = [k for k in ("controller", "catalog") if texts.get(k) != setup.documents.get(k)]
            report.failures.append(f"integrity: run_info {i} holds another {' and '.join(which)} than the attachment")
        if announced_model != attached["model"]:
            report.failures.append(f"integrity: run_info {i} holds another model than the attachment")
        for what, sha in announced.items():
            if sha != attached[what]:
                report.failures.append(
                    f"integrity: run_info {i} announces {what} {sha[:12]}, the attachment is {attached[what][:12]}"
                )
