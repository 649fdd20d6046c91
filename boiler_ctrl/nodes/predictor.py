"""Predictor node: frames in, the next tick's affine prediction (with compensation) out.

Publishes one Prediction per frame, ``valid=False`` with the reason when it cannot predict, so
every tick flows through the graph. The model's identity and the configuration go out once on
/controller/run_info (transient local) for late joiners and for the recording.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

import numpy as np
from boiler_ctrl_msgs.msg import PlantFrame, Prediction, RunInfo
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from boiler_ctrl import __version__
from boiler_ctrl.core import topics
from boiler_ctrl.core.compensator import ErrorCompensator, load_state, save_state
from boiler_ctrl.core.config import load_config
from boiler_ctrl.core.documents import MODEL_MAX_BYTES, read_text
from boiler_ctrl.core.errors import BoilerCtrlError, ModelError
from boiler_ctrl.core.features import usable_mask
from boiler_ctrl.core.hashing import canonical_json
from boiler_ctrl.core.model import model_from_json_text
from boiler_ctrl.core.predictor import OnlinePredictor
from boiler_ctrl.core.validation import FrameValidator, InputState, ValidatedFrame
from boiler_ctrl.nodes.common import (
    OK,
    STATE_QOS,
    TICK_QOS,
    WARN,
    catalog_of,
    declare_parameters,
    diagnostics,
    now_ns,
    run,
)
from boiler_ctrl.nodes.convert import prediction_to_msg, stamp_ns, time_msg


class PredictorNode(Node):
    def __init__(self, **kwargs: Any) -> None:
        super().__init__("predictor", **kwargs)
        params = declare_parameters(self, "predictor")
        model_path, self.source = params["model"], params["source"]
        self.state_file, self.state_every = params["state_file"], params["state_every_ticks"]
        if not model_path:
            raise BoilerCtrlError("predictor: parameter 'model' is required")
        self.catalog = catalog_of(params)
        self.config = load_config(self.catalog, params["config"] or None)
        self.model_text = read_text(model_path, "model file", ModelError, MODEL_MAX_BYTES)
        self.model = model_from_json_text(self.model_text, model_path)
        self.model.check_catalog(self.catalog, model_path)
        self.model_sha256 = self.model.sha256
        self.instance = f"predictor pid {os.getpid()} started {time.time_ns()}"
        compensator = self._restore_compensator()
        self.predictor = OnlinePredictor(
            self.model, self.catalog, self.config.compensation_window, compensator=compensator
        )
        self.validator = FrameValidator(self.catalog, self.config.inputs)
        self.ticks = 0
        self.pub = self.create_publisher(Prediction, topics.PREDICTION, TICK_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, TICK_QOS)
        self.info_pub = self.create_publisher(RunInfo, topics.RUN_INFO, STATE_QOS)
        self.create_subscription(PlantFrame, topics.PLANT_FRAME, self.on_frame, TICK_QOS)
        self.announced = False
        self._publish_run_info()

    def _restore_compensator(self) -> ErrorCompensator | None:
        if not self.state_file or not Path(self.state_file).exists():
            return None
        try:
            compensator, _ = ErrorCompensator.from_state(
                load_state(Path(self.state_file)), self.model.sha256, len(self.catalog.targets), self.state_file
            )
        except BoilerCtrlError as err:
            self.get_logger().warning(f"compensator state not restored, starting empty: {err}")
            return None
        self.get_logger().info(f"compensator restored from {self.state_file} ({compensator.filled} errors)")
        return compensator

    def _publish_run_info(self) -> None:
        msg = RunInfo()
        msg.header.stamp = time_msg(now_ns(self))
        # which predictor instance announced itself: a new id in a recording is a restart
        msg.header.frame_id = self.instance
        msg.model_sha256 = self.model_sha256
        msg.model_json = self.model_text
        msg.config_sha256 = self.config.sha256
        msg.catalog_sha256 = self.catalog.sha256
        msg.config_json = canonical_json({"controller": self.config.document, "catalog": dict(self.catalog.document)})
        msg.software_version = __version__
        msg.source = self.source
        self.info_pub.publish(msg)

    def on_frame(self, msg: PlantFrame) -> None:
        if not self.announced:
            # once more before the first prediction: a restarted predictor must show in the
            # recording before anything it predicts, even if the start-up announcement was missed
            self._publish_run_info()
            self.announced = True
        stamp = stamp_ns(msg.header.stamp)
        quality = np.frombuffer(bytes(msg.quality), dtype=np.uint8)
        checked = self.validator.check(
            tuple(msg.names), np.asarray(msg.values, dtype=float), quality, stamp, now_ns(self), np.asarray(msg.age_s)
        )
        usable = checked.state is InputState.GOOD and bool(usable_mask(checked.values, self.catalog)[0])
        if checked.state is InputState.GOOD and not usable:
            checked = ValidatedFrame(
                checked.values,
                InputState.DEGRADED,
                "unit not running (controllables outside their operating envelope)",
                (),
            )
        try:
            prediction = self.predictor.observe(stamp, checked.values, usable)
        except BoilerCtrlError as err:
            self._invalid(msg, InputState.DEGRADED, f"frame refused: {err}")
            return
        if prediction is None:
            self._invalid(msg, checked.state, checked.reason or "lag window filling")
            return
        out = prediction_to_msg(self.catalog, prediction, self.model_sha256, now_ns(self))
        out.header.frame_id = self.instance
        out.input_state = int(checked.state)
        self.pub.publish(out)
        self.diag_pub.publish(
            diagnostics(
                self,
                OK,
                "predicting",
                now_ns(self),
                compensated_errors=self.predictor.compensator.filled,
                input_state=checked.state.name,
            )
        )
        self.ticks += 1
        if self.state_file and self.ticks % self.state_every == 0:
            # a restart loses at most state_every_ticks - 1 of the S errors averaged
            save_state(self.predictor.compensator.state(self.model_sha256, stamp), Path(self.state_file))

    def _invalid(self, frame: PlantFrame, state: InputState, reason: str) -> None:
        out = Prediction()
        out.header.stamp = time_msg(now_ns(self))
        out.header.frame_id = self.instance
        out.source_stamp = frame.header.stamp
        out.model_sha256 = self.model_sha256
        out.valid = False
        out.reason = reason
        out.input_state = int(state)
        self.pub.publish(out)
        self.diag_pub.publish(diagnostics(self, WARN, f"no prediction: {reason}", now_ns(self), input_state=state.name))


def main(args: list[str] | None = None) -> int:
    return run(PredictorNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
