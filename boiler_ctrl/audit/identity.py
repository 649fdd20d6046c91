"""Step 2, identity: the catalog, configuration and model the run used, from its attachments, and
whether they are what the running controller announced on /controller/run_info.

Two records of each, written apart: the recorder attaches the files it loaded when the recording
opens, the predictor announces the hash and the whole text of the files it loaded. Each of the
three (catalog, configuration, model) must be the same in both: editing an attachment, or its
hash, or both, fails; only a consistent rewrite of attachments and every announcement goes
unseen, which is what signed recordings are for.
"""

from __future__ import annotations

from typing import Any

from boiler_ctrl.audit.replay import PredictorStates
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


class Announcements:
    """Every /controller/run_info as it is read: each must announce exactly the attached model,
    configuration and catalog; what each predictor instance restored is kept for the replay."""

    def __init__(self, report: AuditReport, setup: ControllerSetup, predictors: PredictorStates) -> None:
        self.report, self.setup, self.predictors = report, setup, predictors
        self.count = 0
        self.source = ""  # what fed the graph (sim, bag, csv, dcs) as the controller announced it

    def message(self, m: RecordedMessage) -> None:
        if m.topic != topics.RUN_INFO:
            return
        info, i = m.msg, self.count
        self.count += 1
        self.source = self.source or str(getattr(info, "source", ""))
        self._check(info, i)
        state_text = str(getattr(info, "compensator_state", ""))
        try:
            state = parse_json(state_text, f"run_info {i} compensator state", RecordingError) if state_text else None
        except BoilerCtrlError as err:
            self.report.failures.append(f"integrity: {err}")
            state = None
        self.predictors.announce(str(info.header.frame_id), state)

    def finish(self) -> None:
        if not self.count:
            self.report.failures.append(
                "integrity: no /controller/run_info in the recording; the model in force is unknown"
            )

    def _check(self, info: Any, i: int) -> None:
        report, setup = self.report, self.setup
        attached = {"model": setup.model_sha256, "configuration": setup.config_sha256, "catalog": setup.catalog_sha256}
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
            return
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


def check_continuation(report: AuditReport, name: str, attachments: dict[str, bytes], first: dict[str, bytes]) -> None:
    """A restarted recorder attaches what it loaded: the same files as the first."""
    differ = sorted(k for k in set(attachments) | set(first) if attachments.get(k) != first.get(k))
    if differ:
        report.failures.append(
            f"integrity: {name} carries another {' and '.join(differ)} than the first file of the recording"
        )
