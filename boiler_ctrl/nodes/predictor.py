"""Predictor node: frames in, the next tick's affine prediction (with compensation) out.

Transport around the tick's first stage (``core.tick.Observer``): each PlantFrame becomes a
received frame, the stage validates it and predicts, and the observation goes out as one
Prediction per frame (``valid=False`` with the reason code when it cannot predict), so every tick
flows through the graph; with the controller's key, signed (``core.link_auth``). The model's
identity, the configuration and the public half of that key go out on /controller/run_info
(transient local) for late joiners and for the recording.

A restarted predictor resumes its compensation from its state file, if the state is this model's
and this unit's and ends before the first frame it sees (``core.compensator``); what it restored
(or that it started empty) goes out on /controller/run_info before its first prediction, so the
recording says where its compensation began.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Any

from boiler_ctrl_msgs.msg import PlantFrame, Prediction, RunInfo
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node

from boiler_ctrl import __version__
from boiler_ctrl.core import topics
from boiler_ctrl.core.compensator import StateRestore, check_restore_time, check_state, load_state, save_state, unit_of
from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.hashing import canonical_json
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.core.tick import Observer
from boiler_ctrl.core.validation import InputState
from boiler_ctrl.nodes.common import (
    OK,
    STATE_QOS,
    TICK_QOS,
    WARN,
    declare_parameters,
    diagnostics,
    follow_plant_clock,
    guard,
    link_keys,
    now_ns,
    run,
    setup_of_params,
)
from boiler_ctrl.nodes.convert import msg_to_received, observation_to_msg, stamp_ns, time_msg


class PredictorNode(Node):
    def __init__(
        self, setup: ControllerSetup | None = None, command_key: Ed25519PrivateKey | None = None, **kwargs: Any
    ) -> None:
        """``setup``: the controller's setup when the launcher has it loaded already (in process);
        otherwise it is read from the ``model``, ``catalog`` and ``config`` parameters.
        ``command_key``: the controller's key, which signs every prediction (else the
        ``command_key`` parameter's file; neither: predictions go out unsigned)."""
        super().__init__("predictor", **kwargs)
        params = declare_parameters(self, "predictor")
        self.signer, _ = link_keys(self, command_key, params["command_key"])
        if self.signer is None:
            self.get_logger().warning(
                "no command key: predictions and solutions go out unsigned and nothing checks them; this graph "
                "cannot command (pass --command-key, or run in one process)"
            )
        self.source = params["source"]
        self.state_file, self.state_every = params["state_file"], params["state_every_ticks"]
        self.state_unsaved = False  # the last save failed (said once)
        self.run_name = params["run"]
        self.setup = setup or setup_of_params(self, params)
        self.unit = unit_of(self.setup.catalog.plant, self.get_namespace().rstrip("/"))
        self.instance = f"predictor pid {os.getpid()} started {time.time_ns()}"
        self.observer = Observer(self.setup)
        self.restore = self._load_state()  # decided at the first frame (is it earlier than that frame?)
        self.restored_json = ""  # the state restored, as announced
        self.ticks = 0
        self.pub = self.create_publisher(Prediction, topics.PREDICTION, TICK_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, TICK_QOS)
        self.info_pub = self.create_publisher(RunInfo, topics.RUN_INFO, STATE_QOS)
        self.plant_clock = follow_plant_clock(self, self.setup, self.diag_pub)
        self.create_subscription(PlantFrame, topics.PLANT_FRAME, guard(self, self.diag_pub, self.on_frame), TICK_QOS)
        self.announced = False
        self._publish_run_info()

    def _load_state(self) -> StateRestore | None:
        if not self.state_file or not Path(self.state_file).exists():
            return None
        setup = self.setup
        try:
            return check_state(
                load_state(Path(self.state_file)),
                model_sha256=setup.model_sha256,
                unit=self.unit,
                n_targets=len(setup.catalog.targets),
                source=self.state_file,
            )
        except BoilerCtrlError as err:
            self.get_logger().warning(f"compensator state not restored, starting empty: {err}")
            return None

    def _restore_before(self, first_stamp_ns: int) -> None:
        """At the first frame: the state goes in if it ends before that frame."""
        restore, self.restore = self.restore, None
        if restore is None:
            return
        try:
            check_restore_time(restore, first_stamp_ns, self.state_file)
        except BoilerCtrlError as err:
            self.get_logger().warning(f"compensator state not restored, starting empty: {err}")
            return
        self.observer = Observer(self.setup, restore.compensator)
        self.restored_json = canonical_json(restore.document)
        self.get_logger().info(
            f"compensator restored from {self.state_file} (run {restore.run!r}, {restore.compensator.filled} errors)"
        )

    def _publish_run_info(self) -> None:
        setup = self.setup
        msg = RunInfo()
        msg.header.stamp = time_msg(now_ns(self))
        # which predictor instance announced itself: a new id in a recording is a restart
        msg.header.frame_id = self.instance
        msg.model_sha256 = setup.model_sha256
        msg.model_json = setup.model_text
        msg.config_sha256 = setup.config_sha256
        msg.catalog_sha256 = setup.catalog_sha256
        msg.config_json = canonical_json(setup.documents)
        msg.software_version = __version__
        msg.source = self.source
        msg.compensator_state = self.restored_json
        if self.signer is not None:  # what an audit checks the recorded links with
            msg.link_public_key = self.signer.public_raw
        self.info_pub.publish(msg)

    def on_frame(self, msg: PlantFrame) -> None:
        self.plant_clock.frame(stamp_ns(msg.header.stamp))  # before the frame is judged against the clock
        if not self.announced:
            self._restore_before(stamp_ns(msg.header.stamp))
            # once more before the first prediction, with the state restored: a restarted
            # predictor must show in the recording before anything it predicts
            self._publish_run_info()
            self.announced = True
        observation = self.observer.observe(msg_to_received(msg, now_ns(self)))
        out = observation_to_msg(self.setup.catalog, observation, self.setup.model_sha256, now_ns(self))
        out.header.frame_id = self.instance
        if self.signer is not None:
            out.signature = self.signer.signature(out)
        self.pub.publish(out)
        if observation.prediction is None:
            status = diagnostics(
                self,
                WARN,
                f"no prediction: {observation.reason}",
                now_ns(self),
                input_state=observation.input_state.name,
            )
        else:
            status = diagnostics(
                self,
                OK,
                "predicting",
                now_ns(self),
                compensated_errors=self.observer.compensator.filled,
                input_state=InputState.GOOD.name,
            )
        self.diag_pub.publish(status)
        if observation.prediction is None:
            return
        self.ticks += 1
        if self.state_file and self.ticks % self.state_every == 0:
            # a restart loses at most state_every_ticks - 1 of the S errors averaged
            compensator = self.observer.compensator
            document = compensator.state(self.setup.model_sha256, observation.stamp_ns, self.unit, self.run_name)
            try:
                save_state(document, Path(self.state_file))
            except OSError as err:  # a full disk must not stop the prediction; a restart would lose it
                if not self.state_unsaved:
                    self.get_logger().warning(
                        f"compensator state not saved to {self.state_file}: {err.strerror or err}"
                    )
                self.state_unsaved = True
            else:
                self.state_unsaved = False


def main(args: list[str] | None = None) -> int:
    return run(PredictorNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
