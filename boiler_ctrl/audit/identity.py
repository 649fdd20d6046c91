"""Step 2, identity: the catalog, configuration and model the run used, from its attachments, and
whether they are what the running controller announced on /controller/run_info."""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

from boiler_ctrl.audit.report import AuditReport
from boiler_ctrl.audit.scan import RecordedMessage
from boiler_ctrl.core import topics
from boiler_ctrl.core.catalog import Catalog, catalog_from_document
from boiler_ctrl.core.config import ControllerConfig, config_from_document
from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.model import LinearModelSet, model_from_json_text
from boiler_ctrl.io.recording import ATTACHMENT_CONFIG, ATTACHMENT_MODEL


@dataclass(frozen=True)
class Identity:
    catalog: Catalog
    config: ControllerConfig
    model: LinearModelSet


def load_identity(report: AuditReport, attachments: dict[str, bytes]) -> Identity | None:
    """Parse and check the attachments; None (with the failure in ``report``) when they do not hold."""
    try:
        model_text = attachments[ATTACHMENT_MODEL].decode()
        config_doc = json.loads(attachments[ATTACHMENT_CONFIG])
    except (KeyError, ValueError) as err:
        report.failures.append(f"integrity: model or configuration attachment missing or unreadable ({err})")
        return None
    try:
        catalog = catalog_from_document(config_doc["catalog"], source="recording catalog")
        config = config_from_document(config_doc["controller"], catalog, source="recording configuration")
        model = model_from_json_text(model_text, "recording model attachment")
        model.check_catalog(catalog, "recording model attachment")
    except (BoilerCtrlError, KeyError) as err:
        report.failures.append(f"integrity: {err}")
        return None
    return Identity(catalog, config, model)


def check_announcements(report: AuditReport, messages: Sequence[RecordedMessage], identity: Identity) -> None:
    """Every run_info must announce exactly the attached model and configuration."""
    infos = [m.msg for m in messages if m.topic == topics.RUN_INFO]
    if not infos:
        report.failures.append("integrity: no /controller/run_info in the recording; the model in force is unknown")
    model_sha, config_sha = identity.model.sha256, identity.config.sha256
    for i, info in enumerate(infos):
        if info.model_sha256 != model_sha:
            report.failures.append(
                f"integrity: run_info {i} announces model {info.model_sha256[:12]}, the attachment is {model_sha[:12]}"
            )
        if info.config_sha256 != config_sha:
            report.failures.append(
                f"integrity: run_info {i} announces configuration {info.config_sha256[:12]}, the attachment is {config_sha[:12]}"
            )
