"""Setpoint node (managed): the final gate before the DCS, with its heartbeat, mode and watchdog.

Transport around the tick's third stage (``core.gate.SetpointGate``): each Solution, with the
controllables of the frame it answers and the DCS's freshest read-back, becomes a gate input (a
solution that overtook its frame on the network waits for it, ``FRAME_WAIT_S`` at most); the
decision goes out on /controller/decision every tick, and as a signed command
(``core.command_auth``) on /controller/setpoint in the commanding modes (ON, IDENTIFY) only. The
mode is announced on /controller/mode on every change and can be requested on
/controller/set_mode. With the command key, only solutions signed with it (the optimizer's,
``core.link_auth``) are decided: any other is refused and named on /diagnostics, and never
decides, waits or feeds the watchdog.

Besides bad input, the gate holds for what this node observes around the ticks
(``core.health``): no frames (counted from the start, never from time 0), the plant not following
the commands, the recorder not recording (``expect_recorder``), and, behind a DCS bridge
(``expect_bridge``), the bridge's word that someone else is on the command path, or no word on the
scan a solution answers. Each cause is said on the console, on /diagnostics (ERROR; WARN for no
frames) and on /controller/mode, and the controller resumes when it is gone (the plant not
following: when an operator requests ON or IDENTIFY again).

Lifecycle: ``configure`` loads the setup and creates publishers, subscriptions and the service;
``activate`` starts deciding; ``deactivate`` stops every command (the DCS keeps its base
control); ``cleanup`` releases what ``configure`` made. The node never drives its own
transitions: ``boiler-ctrl run``, a launch file or a lifecycle manager does (through the
``change_state`` service), or with ``autostart`` the console script's main. The recording is the
recorder node's.
"""

from __future__ import annotations

import json
import os
import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
from boiler_ctrl_msgs.msg import CommandPath, ModeState, PlantFrame, RecorderState, SetpointCommand, Solution
from boiler_ctrl_msgs.srv import SetMode
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PrivateKey
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from boiler_ctrl.core import topics
from boiler_ctrl.core.command_auth import CommandFields, CommandSigner
from boiler_ctrl.core.command_check import FrameCheck
from boiler_ctrl.core.errors import BoilerCtrlError
from boiler_ctrl.core.gate import COMMANDING, Mode, Readback, SetpointGate, mode_name
from boiler_ctrl.core.health import FrameWatch, HealthBoard, HoldCause, PlantFollowWatch, watchdog_s
from boiler_ctrl.core.link_auth import LinkVerifier, RefusalTally
from boiler_ctrl.core.participants import cause_of, foreign_writers, full_name, second_writers
from boiler_ctrl.core.reasons import ReasonCode, code_of
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.io.command_keys import HOW_TO_MAKE
from boiler_ctrl.io.signing import load_private_key
from boiler_ctrl.nodes.common import (
    ERROR,
    OK,
    REFUSALS_SAID_EVERY_S,
    STATE_QOS,
    TICK_QOS,
    WARN,
    PlantClockSource,
    declare_parameters,
    diagnostics,
    follow_plant_clock,
    guard,
    now_ns,
    run,
    say_refused,
    setup_of_params,
)
from boiler_ctrl.nodes.convert import (
    decision_to_msg,
    msg_to_frame,
    msg_to_gate_input,
    msg_to_readback,
    stamp_ns,
    time_msg,
)

WATCH_PERIOD_S = 0.25  # wall: how often frames' silence and the watchdog are looked at
REPEAT_S = 5.0  # wall: a cause in force is said again on /diagnostics this often while no ticks come
# wall: how long a solution that overtook its frame (two topics deliver in any order) waits for it;
# without it the gate refuses, for the move would be checked from an older frame
FRAME_WAIT_S = 2.0
# solutions that may wait at once, each for a frame at most this many ticks ahead of the newest
# seen; any other is decided at once (and refused): a participant that floods the topic with
# future stamps cannot fill the node with waiting solutions or hold a clean stop
WAITING_KEPT = 2
WAIT_AHEAD_TICKS = 2
# the one writer of each topic the decision rests on: any other participant there holds the gate
FRAME_WRITERS = ("plant_sim", "sensor_replay", "dcs_bridge")
WARN_ONLY = frozenset({ReasonCode.NO_FRAMES, ReasonCode.RECORDER_NOT_READY})  # the rest are ERROR


class SetpointNode(LifecycleNode):
    def __init__(
        self, setup: ControllerSetup | None = None, command_key: Ed25519PrivateKey | None = None, **kwargs: Any
    ) -> None:
        super().__init__("setpoint", **kwargs)
        self.params = declare_parameters(self, "setpoint")
        self.given_setup, self.given_key = setup, command_key
        self.initial_mode = self.params["mode"]
        self.hold_ticks = self.params["command_hold_ticks"]
        self.stats_file = self.params["stats_file"]
        self.expect_recorder, self.expect_bridge = self.params["expect_recorder"], self.params["expect_bridge"]
        # which setpoint instance decided: a new id in a recording is a restart (the heartbeat begins again)
        self.instance = f"setpoint pid {os.getpid()} started {time.time_ns()}"
        self.gate: SetpointGate | None = None
        self.active = False
        self.latest_frame_ns = -1
        self.u_now: np.ndarray | None = None
        self.frame_values: np.ndarray | None = None  # the newest frame, catalog order (its sums' signals)
        self.readback: Readback | None = None
        self.published_mode: tuple[Mode, tuple[ReasonCode, ...]] | None = None
        self.ticks, self.commands = self._served_before()
        self.decisions = 0  # published on /controller/decision by this instance
        self.latest_decided_ns = -1
        self.waiting: dict[int, tuple[Solution, float]] = {}  # answers stamp -> solution ahead of its frame, deadline
        self.board = HealthBoard()
        self.path_report: CommandPath | None = None
        self.sent: dict[int, np.ndarray] = {}  # answers stamp -> values, until the bridge says what became of it
        self.sign_s: list[float] = []  # wall seconds to sign each command
        self.links: LinkVerifier | None = None  # checks that a solution is the optimizer's
        self.refusals = RefusalTally(REFUSALS_SAID_EVERY_S)  # solutions not signed by the controller's key
        self.said_at = 0.0
        self.recording = False  # the recorder's last word
        self.plant_clock: PlantClockSource | None = None  # under sim time: /clock, guarded
        # the transitions are driven from outside: run, a launch file, a lifecycle manager, or
        # with ``autostart`` the console script's main (nodes.common.run)

    def _served_before(self) -> tuple[int, int]:
        """A restarted node goes on counting where the one before it stopped (its stats file)."""
        try:
            previous = json.loads(Path(self.stats_file).read_text()) if self.stats_file else {}
            return int(previous.get("ticks", 0)), int(previous.get("commands", 0))
        except (OSError, ValueError):
            return 0, 0

    def _write_stats(self) -> None:
        if self.stats_file:
            tmp = Path(f"{self.stats_file}.partial")
            tmp.write_text(json.dumps({"ticks": self.ticks, "commands": self.commands}))
            tmp.replace(self.stats_file)

    # --- lifecycle ---------------------------------------------------------------------------
    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        params = self.params
        try:
            self.setup = self.given_setup or setup_of_params(self, params)
            mode = Mode[str(self.initial_mode).upper()]
            if mode is Mode.HOLD:
                raise BoilerCtrlError("mode HOLD cannot be requested")
            key = self.given_key or (load_private_key(params["command_key"]) if params["command_key"] else None)
        except (BoilerCtrlError, KeyError) as err:
            self.get_logger().error(f"configure failed: {err}")
            return TransitionCallbackReturn.FAILURE
        setup, catalog = self.setup, self.setup.catalog
        self.signer = CommandSigner(key) if key is not None else None
        # the optimizer signs with the same key: a solution that does not verify is not its
        self.links = LinkVerifier(key.public_key(), self.get_namespace()) if key is not None else None
        self.watchdog_s = watchdog_s(params["watchdog_s"], catalog.tick_s)
        self.tick_ns = round(catalog.tick_s * 1e9)
        self.max_ahead_s = setup.config.inputs.max_age_s  # the predictor's limit on a frame's stamp, both ways
        sim_time = bool(self.get_parameter("use_sim_time").value)
        self.frames = FrameWatch(catalog.tick_s, sim_time, params["frames_wait_s"])
        self.follow = PlantFollowWatch.of(setup)
        self.gate = SetpointGate(setup.limits, catalog.tick_s, mode, self.hold_ticks)
        self.frame_check = FrameCheck.of(setup)
        self.command_pub = self.create_lifecycle_publisher(SetpointCommand, topics.SETPOINT, TICK_QOS)
        self.decision_pub = self.create_lifecycle_publisher(SetpointCommand, topics.DECISION, TICK_QOS)
        self.mode_pub = self.create_lifecycle_publisher(ModeState, topics.MODE, STATE_QOS)
        self.diag_pub = self.create_lifecycle_publisher(DiagnosticArray, topics.DIAGNOSTICS, TICK_QOS)
        if self.plant_clock is None:  # once per node: a second configure keeps the first's guard
            self.plant_clock = follow_plant_clock(self, setup, self.diag_pub)
        self.plant_clock.diag_pub = self.diag_pub
        guard = self._guard
        self.subs = [
            self.create_subscription(PlantFrame, topics.PLANT_FRAME, guard(self.on_frame), TICK_QOS),
            self.create_subscription(Solution, topics.SOLUTION, guard(self.on_solution), TICK_QOS),
            self.create_subscription(PlantFrame, topics.READBACK, guard(self.on_readback), TICK_QOS),
        ]
        if self.expect_recorder:
            self.subs.append(
                self.create_subscription(RecorderState, topics.RECORDED, guard(self.on_recorded), STATE_QOS)
            )
        if self.expect_bridge:
            self.subs.append(self.create_subscription(CommandPath, topics.COMMAND_PATH, guard(self.on_path), TICK_QOS))
        self.mode_srv = self.create_service(SetMode, topics.SET_MODE, self.on_set_mode)
        # wall time: under sim time the plant clock stands still when nothing publishes it
        self.watch_timer = self.create_timer(
            WATCH_PERIOD_S, guard(self.on_watch), clock=Clock(clock_type=ClockType.STEADY_TIME)
        )
        self.last_watchdog_s = 0.0
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = True
        result = super().on_activate(state)
        self.frames.start(now_ns(self), time.monotonic_ns())
        self._need_key()
        self._follow_health(ReasonCode.ACTIVATED, ReasonCode.ACTIVATED.text)
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._decide_waiting(everything=True)  # each refused (its frame has not come), said and recorded
        say_refused(self, self.diag_pub, self.refusals.flush(time.monotonic()), topics.SOLUTION)
        self.active = False
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        for sub in self.subs:
            self.destroy_subscription(sub)
        self.destroy_timer(self.watch_timer)
        self.destroy_service(self.mode_srv)
        for pub in (self.command_pub, self.decision_pub, self.mode_pub, self.diag_pub):
            self.destroy_lifecycle_publisher(pub)
        self.gate = None
        return TransitionCallbackReturn.SUCCESS

    def destroy_node(self) -> None:
        if self.active:
            say_refused(self, self.diag_pub, self.refusals.flush(time.monotonic()), topics.SOLUTION)
        self._write_stats()
        super().destroy_node()

    def settled(self) -> bool:
        """True when the latest frame has its decision: what a clean stop waits for, once the
        source has stopped."""
        return not self.waiting and self.latest_decided_ns >= self.latest_frame_ns

    # --- what is observed around the ticks ----------------------------------------------------
    def _need_key(self) -> None:
        """Without a command key nothing can be signed: a commanding mode holds (and is refused
        when requested)."""
        cause = None
        if (
            self.signer is None
            and self.gate is not None
            and (self.gate.mode in COMMANDING or self.gate.mode is Mode.HOLD)
        ):
            cause = HoldCause(ReasonCode.NO_COMMAND_KEY, f"restart with a key: {HOW_TO_MAKE}")
        self.board.report("key", cause)

    def _far_ahead(self, stamp_ns: int) -> bool:
        """More than ``inputs.max_age_s`` ahead of this node's clock (a sim clock at 0 has nothing
        to measure against): an incoming stamp so far ahead is refused (``_ahead``), and a kept one
        that is now (taken under a forged clock that has come back since) is the plant's present
        no longer."""
        now = now_ns(self)
        return bool(now) and stamp_ns - now > self.max_ahead_s * 1e9

    def _ahead(self, stamp_ns: int, what: str) -> bool:
        """A stamp too far ahead of this node's clock: taken as the plant's present, it would make
        every genuine solution late, for good. Said, and ignored."""
        if not self._far_ahead(stamp_ns):
            return False
        now = now_ns(self)
        text = (
            f"{what} stamped {(stamp_ns - now) / 1e9:.0f} s ahead of this node's clock "
            f"(limit {self.max_ahead_s:g} s) ignored"
        )
        self.get_logger().warning(text)
        self.diag_pub.publish(diagnostics(self, WARN, text, now))
        return True

    def on_frame(self, msg: PlantFrame) -> None:
        assert self.plant_clock is not None
        self.plant_clock.frame(stamp_ns(msg.header.stamp))  # before the frame is judged against the clock
        try:
            frame = msg_to_frame(self.setup.catalog, msg)
        except BoilerCtrlError:
            return
        if self._ahead(frame.stamp_ns, "frame"):
            return
        now = now_ns(self)
        self.frames.frame(now, time.monotonic_ns())
        # a late, older frame is not the plant's present; nor is a newest frame now far ahead of
        # this node's clock (taken under a forged clock that has come back since)
        left_behind = self._far_ahead(self.latest_frame_ns)
        if left_behind:
            self.latest_decided_ns = min(self.latest_decided_ns, frame.stamp_ns - 1)
        if frame.stamp_ns >= self.latest_frame_ns or left_behind:
            self.latest_frame_ns = frame.stamp_ns
            self.u_now = frame.values[self.setup.u_cols]
            self.frame_values = frame.values
            self.board.report("plant", self.follow.frame(frame.stamp_ns, self.u_now))
        self.board.report("frames", None)
        self._follow_health(ReasonCode.HOLD_CLEARED, ReasonCode.HOLD_CLEARED.text)
        self._decide_waiting()  # those whose frame (or a newer one: then they are late) has come

    def on_readback(self, msg: PlantFrame) -> None:
        try:
            readback = msg_to_readback(self.setup.catalog, msg)
        except BoilerCtrlError:
            return
        if self._ahead(readback.stamp_ns, "read-back"):
            return
        if (
            self.readback is None
            or readback.stamp_ns >= self.readback.stamp_ns
            or self._far_ahead(self.readback.stamp_ns)
        ):
            self.readback = readback

    def on_recorded(self, msg: RecorderState) -> None:
        self.recording = bool(msg.recording)
        cause = (
            None
            if msg.recording
            else HoldCause(ReasonCode.RECORDING_FAILED, msg.reason.removeprefix("recording failed: "))
        )
        self.board.report("recorder", cause)
        self._follow_health(ReasonCode.HOLD_CLEARED, ReasonCode.HOLD_CLEARED.text)

    def on_path(self, msg: CommandPath) -> None:
        """The bridge's word: who else is on the command path, and what became of a command."""
        self.path_report = msg
        cause = None if msg.clean else HoldCause(code_of(msg.reason_code), msg.reason)
        self.board.report("path", cause)
        answered = int(msg.command_stamp.sec) * 10**9 + int(msg.command_stamp.nanosec)
        values = self.sent.pop(answered, None)
        if values is not None and msg.command_code == ReasonCode.FORWARDED:
            self.follow.commanded(answered, values)  # only a forwarded command can be followed
        self._follow_health(ReasonCode.HOLD_CLEARED, ReasonCode.HOLD_CLEARED.text)

    def _path_verified(self, answers_ns: int) -> HoldCause | None:
        """Behind a bridge: its word on this scan (or the one before), and nobody else writing it."""
        report_topic = self.resolve_topic_name(topics.COMMAND_PATH)
        if self.count_publishers(report_topic) > 1:
            writers = [
                full_name(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(report_topic)
            ]
            return cause_of(foreign_writers(report_topic, writers, full_name(self.get_namespace(), "dcs_bridge")))
        report = self.path_report
        scan = -1 if report is None else int(report.scan_stamp.sec) * 10**9 + int(report.scan_stamp.nanosec)
        if scan < answers_ns - self.tick_ns:
            return HoldCause(
                ReasonCode.COMMAND_PATH_UNVERIFIED, f"no word from the DCS bridge on {report_topic} for this scan"
            )
        return None

    def _writers(self) -> HoldCause | None:
        """Anyone but the optimizer writing solutions, but the graph's one source writing frames,
        but this node writing the mode (on which the optimizer superimposes test moves) or the
        decisions (which pace a lockstep source), but the predictor announcing the run (its model,
        link key), or but the recorder saying what is on disk (a forged "recording" would hide a
        recorder that cannot write); under
        sim time, a second name writing the plant clock (its one writer is the source or the DCS
        side, whose name the graph does not know)."""
        namespace, found = self.get_namespace(), []
        watched = [
            (topics.SOLUTION, ("optimizer",)),
            (topics.PLANT_FRAME, FRAME_WRITERS),
            (topics.MODE, ("setpoint",)),
            (topics.DECISION, ("setpoint",)),
            (topics.RUN_INFO, ("predictor",)),
        ]
        if self.expect_recorder:
            watched.append((topics.RECORDED, ("recorder",)))
        for topic, names in watched:
            full = self.resolve_topic_name(topic)
            writers = [full_name(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(full)]
            # a killed optimizer or source stays listed beside its restarted successor for its lease:
            # holding for that would hold a fast replay to its end (the bridge, which watches the
            # command path, does hold for it)
            found += foreign_writers(full, writers, [full_name(namespace, n) for n in names], restarts_linger=True)
        if self.frames.sim_time:
            clock = self.resolve_topic_name(topics.CLOCK)
            found += second_writers(
                clock, [full_name(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(clock)]
            )
        return cause_of(found)

    def on_watch(self) -> None:
        """Frames' silence (HOLD) and the solution watchdog (ERROR), on the wall clock."""
        if not self.active or self.gate is None:
            return
        self._decide_waiting(expired=time.monotonic())  # frames that did not come: refused, said and recorded
        say_refused(self, self.diag_pub, self.refusals.due(time.monotonic()), topics.SOLUTION)
        ros, wall = now_ns(self), time.monotonic_ns()
        silent = self.frames.no_frames(ros, wall)
        cause = None
        if silent:
            frame_topic = self.resolve_topic_name(topics.PLANT_FRAME)
            clock = self.resolve_topic_name("/clock") if self.frames.sim_time else ""
            listens = f"listening on {frame_topic}" + (f" and {clock}" if clock else "")
            cause = HoldCause(ReasonCode.NO_FRAMES, f"{silent}; namespace {self.get_namespace()}, {listens}")
        self.board.report("frames", cause)
        self._follow_health(ReasonCode.HOLD_CLEARED, ReasonCode.HOLD_CLEARED.text)
        silence = self.frames.silence(ros, wall)
        if silence.solutions_s > self.watchdog_s and time.monotonic() - self.last_watchdog_s > min(
            self.watchdog_s / 4, 10.0
        ):
            self.last_watchdog_s = time.monotonic()
            since = "since the last" if self.frames.last_solution_ros_ns is not None else "since the start"
            message = f"no fresh solution for {silence.solutions_s:.0f} s ({since}); no commands, heartbeat stopped"
            self.diag_pub.publish(
                diagnostics(self, ERROR, message, ros, silent_solutions_s=f"{silence.solutions_s:.1f}")
            )
        elif not self.board.health.ok and time.monotonic() - self.said_at > REPEAT_S:
            self._say_health(ros, silence.frames_s)

    def _follow_health(self, code: ReasonCode, reason: str) -> None:
        """The gate follows what is observed; a change of mode or of the causes is announced."""
        if self.gate is None or not self.active:
            return
        before = {c.code: c for c in self.gate.health.causes}
        self.gate.follow_health(self.board.health)
        after = {c.code: c for c in self.gate.health.causes}
        for cause_code, cause in after.items():
            if cause_code not in before:
                if cause_code in WARN_ONLY:  # (rclpy's logger takes one severity per call site)
                    self.get_logger().warning(f"HOLD cause: {cause.text}")
                else:
                    self.get_logger().error(f"HOLD cause: {cause.text}")
        for cause_code, cause in before.items():
            if cause_code not in after:
                self.get_logger().info(f"HOLD cause gone: {cause.text}")
        self._publish_mode(code, reason)
        if before.keys() != after.keys():
            self._say_health(now_ns(self), self.frames.silence(now_ns(self), time.monotonic_ns()).frames_s)

    def _say_health(self, now: int, frames_silent_s: float) -> None:
        assert self.gate is not None
        causes = self.gate.health.causes
        self.said_at = time.monotonic()
        if not causes:
            return
        level = WARN if all(c.code in WARN_ONLY for c in causes) else ERROR
        self.diag_pub.publish(
            diagnostics(
                self,
                level,
                "; ".join(c.text for c in causes),
                now,
                mode=self.gate.mode.name,
                reason_code=int(causes[0].code),
                silent_frames_s=f"{frames_silent_s:.1f}",
            )
        )

    # --- the tick ------------------------------------------------------------------------------
    def on_solution(self, msg: Solution) -> None:
        if not self._genuine(msg):
            return
        self.frames.solution(now_ns(self))
        if not self.active or self.gate is None:
            return
        answers = stamp_ns(msg.source_stamp)
        ahead = answers > self.latest_frame_ns
        near = self.latest_frame_ns < 0 or answers <= self.latest_frame_ns + WAIT_AHEAD_TICKS * self.tick_ns
        if ahead and near and answers not in self.waiting:
            self.waiting[answers] = (msg, time.monotonic() + FRAME_WAIT_S)
            while len(self.waiting) > WAITING_KEPT:
                self._decide_one(min(self.waiting))  # the oldest waits no longer
            return
        # its frame is here, or it answers a stamp that already waits, or one too far ahead: at once
        self._decide(msg)

    def _genuine(self, msg: Solution) -> bool:
        """Signed by the controller's key (or no key to check with: then nothing is commanded).
        Anything else is no solution: it decides nothing, waits for nothing, feeds no watchdog,
        and is named (the genuine solution for the scan is decided as it comes)."""
        if self.links is None:
            return True
        verdict = self.links.verify(msg)
        if not verdict.ok:
            say_refused(self, self.diag_pub, self.refusals.refused(verdict, time.monotonic()), topics.SOLUTION)
        return verdict.ok

    def _decide_waiting(self, *, expired: float | None = None, everything: bool = False) -> None:
        """Decide, oldest first, the waiting solutions whose frame (or a newer one) has come, those
        past their deadline (``expired``: now, monotonic), or all."""
        for answers in sorted(self.waiting):
            deadline = self.waiting[answers][1]
            if everything or answers <= self.latest_frame_ns or (expired is not None and expired > deadline):
                self._decide_one(answers)

    def _decide_one(self, answers: int) -> None:
        msg, _ = self.waiting.pop(answers)
        self._decide(msg)

    def _guard(self, callback: Any) -> Any:
        return guard(self, self.diag_pub, callback)

    def _decide(self, msg: Solution) -> None:
        """One solution to a decision, against the newest frame seen (the gate refuses it unless
        that is the frame it answers); guarded on its own, so that one bad message among those
        waiting does not keep the others from their decisions."""
        self._guard(self._decide_unguarded)(msg)

    def _decide_unguarded(self, msg: Solution) -> None:
        assert self.gate is not None
        catalog = self.setup.catalog
        self.board.report("writers", self._writers())
        tick = msg_to_gate_input(catalog, msg, self.latest_frame_ns, self.u_now, self.readback)
        if tick.accepted and tick.answers_ns == self.latest_frame_ns and self.frame_values is not None:
            mode = self.gate.resume_mode if self.gate.mode is Mode.HOLD else self.gate.mode
            tick = replace(tick, frame_check=self.frame_check.why(tick.values, self.frame_values, int(mode)))
        if self.expect_recorder and not self.recording and self.board.cause("recorder") is None:
            self.board.report("recorder", HoldCause(ReasonCode.RECORDER_NOT_READY))  # nothing unrecorded goes out
        if self.expect_bridge:
            self.board.report("bridge", self._path_verified(tick.answers_ns))
        self._follow_health(ReasonCode.HOLD_CLEARED, ReasonCode.HOLD_CLEARED.text)
        decision = self.gate.decide(tick)
        if decision.code is ReasonCode.TEST_MOVE_OUT_OF_MODE:
            self.published_mode = None  # the optimizer took another mode for this one's: say it again
            self._publish_mode(decision.code, f"mode {self.gate.mode.name} said again: {decision.reason}")
        self._publish_mode(ReasonCode.INPUTS_GOOD, ReasonCode.INPUTS_GOOD.text)
        now = now_ns(self)
        out = decision_to_msg(catalog, decision, tick.answers_ns, now)
        out.header.frame_id = self.instance
        if decision.publish and self._sign(out):
            self.command_pub.publish(out)
            self.commands += 1
            assert decision.values is not None
            if self.expect_bridge:
                self.sent = {s: v for s, v in self.sent.items() if s >= tick.answers_ns - 4 * self.tick_ns}
                self.sent[tick.answers_ns] = decision.values
            else:
                self.follow.commanded(tick.answers_ns, decision.values)
        self.decision_pub.publish(out)
        self.decisions += 1
        self._publish_diagnostics(decision.publish, decision.reason, decision.heartbeat, msg, now)
        # a tick served is a frame decided for the first time: a copy, a late answer or a stamp ahead
        # of every frame (a forger's) settles nothing, and must not end a run of --ticks N early
        if self.latest_decided_ns < tick.answers_ns <= self.latest_frame_ns:
            self.latest_decided_ns = tick.answers_ns
            self.ticks += 1
            if self.ticks % 10 == 0:
                self._write_stats()

    def _sign(self, msg: SetpointCommand) -> bool:
        """Sign a command (sequence and signature into ``msg``); False without a key."""
        if self.signer is None:
            return False
        started = time.perf_counter()
        msg.sequence = self.signer.next_sequence(time.time_ns())
        fields = CommandFields(
            self.get_namespace(),
            tuple(msg.names),
            tuple(msg.values),
            int(msg.source_stamp.sec) * 10**9 + int(msg.source_stamp.nanosec),
            int(msg.heartbeat),
            int(msg.mode),
            int(msg.sequence),
        )
        msg.signature = self.signer.sign(fields)
        self.sign_s.append(time.perf_counter() - started)
        return True

    def on_set_mode(self, request: SetMode.Request, response: SetMode.Response) -> SetMode.Response:
        assert self.gate is not None
        try:
            mode = Mode(request.mode)
        except ValueError:
            response.accepted, response.message = False, f"unknown mode {request.mode}"
        else:
            if mode in COMMANDING and self.signer is None:
                response.accepted, response.message = False, f"{ReasonCode.NO_COMMAND_KEY.text}; {HOW_TO_MAKE}"
            else:
                if mode in COMMANDING:
                    self.follow.acknowledge()  # an operator takes the plant not following as looked at
                    self.board.report("plant", None)
                    self.gate.follow_health(self.board.health)
                response.accepted, response.message = self.gate.request_mode(mode)
        response.mode = int(self.gate.mode)
        self.get_logger().info(
            f"mode request {mode_name(request.mode)} by {request.requested_by!r}: {response.message}"
        )
        self._publish_mode(
            ReasonCode.OPERATOR_REQUEST, f"requested by {request.requested_by or 'an operator'}: {response.message}"
        )
        return response

    def _publish_mode(self, code: ReasonCode, reason: str) -> None:
        """On every change of mode or of the causes of HOLD (and at activation): the mode is what
        this topic says it is, and why."""
        if self.gate is None:
            return
        held = self.gate.mode is Mode.HOLD
        state = (self.gate.mode, tuple(c.code for c in self.gate.causes) if held else ())
        if self.published_mode == state:
            return
        self.published_mode = state
        if held:
            code, reason = self.gate.hold_code, self.gate.hold_reason
        msg = ModeState(mode=int(self.gate.mode), name=self.gate.mode.name, reason=reason, reason_code=int(code))
        msg.header.stamp = time_msg(now_ns(self))
        msg.header.frame_id = self.instance  # an activation names the instance that decides from here on
        self.mode_pub.publish(msg)
        self.get_logger().info(f"mode {self.gate.mode.name}: {reason}")

    def _publish_diagnostics(self, published: bool, reason: str, heartbeat: int, solution: Solution, now: int) -> None:
        assert self.gate is not None
        causes = self.gate.health.causes
        level = OK if published or self.gate.mode not in COMMANDING else WARN
        if causes:
            level = WARN if all(c.code in WARN_ONLY for c in causes) else ERROR
        self.said_at = time.monotonic()
        self.diag_pub.publish(
            diagnostics(
                self,
                level,
                reason,
                now,
                mode=self.gate.mode.name,
                heartbeat=heartbeat,
                solver_status=solution.status,
                solve_time_s=f"{solution.solve_time_s:.6f}",
                reason_code=int(causes[0].code) if causes else 0,
            )
        )


def main(args: list[str] | None = None) -> int:
    return run(SetpointNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
