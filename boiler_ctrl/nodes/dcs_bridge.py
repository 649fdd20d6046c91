"""DCS bridge: plant tags as ``std_msgs/Float64`` topics in, commands as Float64 topics out.

Each catalog signal arrives on its own topic (default ``/dcs/in/<signal>``; a tag map renames any,
see ``core.tagmap``). Frames are assembled one per DCS scan, never from two (``core.assembly``):
under sim time a scan is the time between two /clock edges, otherwise it begins with its first
tag; a frame goes out as soon as every tag arrived in its scan, or when the scan ends (next scan,
``settle_s`` wall seconds) with what did not arrive flagged STALE with its age, or MISSING. No frame
before every tag was seen once, unless ``frame_timeout_s`` of plant time passed since the first.

The controllables as the plant reports them now go out on /plant/readback when a new scan begins
(the plant moved on) and when all of them arrived in it, so the setpoint gate checks each move
against what the plant holds, not only against the frame.

The last hop trusts no one. Every command on /controller/setpoint is checked here before a single
tag goes out: its signature and a sequence that only rises (``core.command_auth``: unsigned,
wrongly signed, replayed and out-of-order commands are refused), then names, values, bounds, move
limits and sums against the frames and read-back this bridge assembled and the last command it
forwarded (``core.command_check``, the controller's own gate and sum check in instances of its
own). A command for a scan the plant has left would land a tick late: it is not forwarded. What
passes goes out once whole (``dcs/out/command``: the signed SetpointCommand, for a DCS that takes a
command atomically and checks its signature) and tag by tag: the echo of the scan it answers on
``dcs/out/answers_scan_s`` first, the values on ``dcs/out/<signal>``, the heartbeat. A refusal
publishes nothing for that scan and is logged, counted and said on /diagnostics (ERROR).

Each scan it also looks at who writes the command path (``core.participants``): controller/setpoint
may have only the setpoint node as publisher, every dcs/out topic and the frames only this bridge,
every dcs/in tag one writer (the DCS's, whatever its name), and the graph's node names may each
be taken once. Anyone else is named on the console (ERROR), on
/diagnostics and in its word on ``controller/command_path``, which the setpoint node holds on.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

from boiler_ctrl_msgs.msg import CommandPath, PlantFrame, SetpointCommand
from cryptography.hazmat.primitives.asymmetric.ed25519 import Ed25519PublicKey
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64

from boiler_ctrl.core import topics
from boiler_ctrl.core.assembly import AssembledFrame, FrameAssembler
from boiler_ctrl.core.command_auth import CommandVerifier
from boiler_ctrl.core.command_check import Check, LastHopCheck
from boiler_ctrl.core.gate import Readback
from boiler_ctrl.core.health import FrameWatch
from boiler_ctrl.core.history import NS_PER_S, iso_from_ns
from boiler_ctrl.core.participants import (
    GRAPH_NODES,
    Finding,
    cause_of,
    duplicate_nodes,
    elsewhere,
    foreign_writers,
    full_name,
    second_writers,
    watched_topics,
)
from boiler_ctrl.core.plant_clock import ClockGuard
from boiler_ctrl.core.reasons import ReasonCode
from boiler_ctrl.core.setup import ControllerSetup
from boiler_ctrl.core.tagmap import load_tag_map
from boiler_ctrl.io.command_keys import load_verify_key
from boiler_ctrl.nodes.common import (
    CLOCK_QOS,
    ERROR,
    TAG_QOS,
    TICK_QOS,
    WARN,
    declare_parameters,
    diagnostics,
    follow_plant_clock,
    now_ns,
    run,
    setup_of_params,
)
from boiler_ctrl.nodes.convert import frame_to_msg, stamp_ns, time_msg

TIMER_PERIOD_S = 0.05  # how often (wall) a scan's settle time is looked at
WATCH_EVERY_S = 1.0  # wall: the command path is looked at this often besides once per scan


class DcsBridgeNode(Node):
    def __init__(
        self, setup: ControllerSetup | None = None, verify_key: Ed25519PublicKey | None = None, **kwargs: Any
    ) -> None:
        super().__init__("dcs_bridge", **kwargs)
        params = declare_parameters(self, "dcs_bridge")
        self.setup = setup or setup_of_params(self, params)
        self.catalog = catalog = self.setup.catalog
        tag_map, startup_timeout_s, settle_s = params["tag_map"], params["frame_timeout_s"], params["settle_s"]
        self.use_clock = bool(self.get_parameter("use_sim_time").value)
        tags = load_tag_map(tag_map, catalog.names, catalog.controllables)
        self.assembler = FrameAssembler(
            len(catalog.names), use_clock=self.use_clock, settle_s=settle_s, startup_timeout_s=startup_timeout_s
        )
        self.u_cols = catalog.columns(catalog.controllables)
        self.is_controllable = {int(c) for c in self.u_cols}
        key = verify_key or (load_verify_key(params["command_verify_key"]) if params["command_verify_key"] else None)
        self.verifier = CommandVerifier(key, self.get_namespace()) if key is not None else None
        self.check = LastHopCheck(self.setup, params["command_hold_ticks"])
        self.frames = FrameWatch(catalog.tick_s, self.use_clock, params["frames_wait_s"])
        self.stats_file = params["stats_file"]
        self.sequence = 0
        self.frame_pub = self.create_publisher(PlantFrame, topics.PLANT_FRAME, TICK_QOS)
        self.readback_pub = self.create_publisher(PlantFrame, topics.READBACK, TICK_QOS)
        self.diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, TICK_QOS)
        self.plant_clock = follow_plant_clock(self, self.setup, self.diag_pub)  # this node's time
        self.scan_clock = ClockGuard.of(self.setup)  # the scans' edges (the time source says refusals)
        self.path_pub = self.create_publisher(CommandPath, topics.COMMAND_PATH, TICK_QOS)
        for i, name in enumerate(catalog.names):
            self.create_subscription(Float64, tags.inputs[name], lambda msg, k=i: self._on_tag(k, msg.data), TAG_QOS)
        if self.use_clock:
            self.create_subscription(ClockMsg, topics.CLOCK, self._on_clock, CLOCK_QOS)
        self.out_pubs = [self.create_publisher(Float64, tags.outputs[name], TAG_QOS) for name in catalog.controllables]
        self.heartbeat_pub = self.create_publisher(Float64, tags.heartbeat, TAG_QOS)
        self.answers_pub = self.create_publisher(Float64, tags.answers, TAG_QOS)
        self.command_pub = self.create_publisher(SetpointCommand, tags.command, TAG_QOS)
        self.create_subscription(SetpointCommand, topics.SETPOINT, self._on_command, TICK_QOS)
        self._watch_setup(tags.inputs.values(), tags.written())
        # wall time: under sim time the plant clock stands still within a scan
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(TIMER_PERIOD_S, self._on_timer, clock=steady)
        self.create_timer(WATCH_EVERY_S, self._on_watch_timer, clock=steady)
        self.frames.start(now_ns(self), time.monotonic_ns())
        self.forwarded = self.refused = self.dropped_commands = 0
        self.verify_s: list[float] = []  # wall seconds to verify each signed command
        self.readback_state: tuple[int, bool] | None = None
        self.stopped = False
        self.findings: tuple[Finding, ...] = ()
        self.last_command: tuple[int, int, Check] | None = None  # (answers ns, heartbeat, what became of it)
        self.no_frames_said = False
        if self.verifier is None:
            self.get_logger().error(
                "no command verify key (parameter command_verify_key): every command is refused as unverifiable"
            )

    def _watch_setup(self, inputs: Any, written: tuple[str, ...]) -> None:
        """The command path's topics and their one writer each (full names)."""
        ns = self.get_namespace()
        me, setpoint = self.get_fully_qualified_name(), full_name(ns, "setpoint")
        own = [self.resolve_topic_name(t) for t in (*written, topics.PLANT_FRAME, topics.READBACK, topics.COMMAND_PATH)]
        self.watched = watched_topics({setpoint: [self.resolve_topic_name(topics.SETPOINT)], me: own})
        self.input_topics = [self.resolve_topic_name(t) for t in inputs]
        # the DCS side's own writers, one each whatever its name: its tags, and under sim time its clock
        self.dcs_topics = self.input_topics + ([self.resolve_topic_name(topics.CLOCK)] if self.use_clock else [])

    def stop_frames(self) -> None:
        """Assemble no more frames (the run is ending); commands answering frames already out are
        still forwarded."""
        self.stopped = True

    def stats(self) -> dict[str, Any]:
        return {"forwarded": self.forwarded, "refused": self.refused, "late": self.dropped_commands}

    def destroy_node(self) -> None:
        if self.stats_file:
            Path(self.stats_file).write_text(json.dumps(self.stats()))
        super().destroy_node()

    # --- frames ------------------------------------------------------------------------------
    def _on_clock(self, msg: ClockMsg) -> None:
        edge_ns = stamp_ns(msg.clock)
        if self.scan_clock.edge(edge_ns, time.monotonic()) is not None:
            return  # far from the scans: another writer's, until it is confirmed (core.plant_clock)
        self._emit(self.assembler.on_clock(edge_ns, time.monotonic(), jumped=self.scan_clock.jumped))
        self._readback_if_changed()

    def _on_tag(self, index: int, value: float) -> None:
        self._emit(self.assembler.on_tag(index, value, now_ns(self), time.monotonic()))
        if index in self.is_controllable:
            self._readback_if_changed()

    def _on_timer(self) -> None:
        self._emit(self.assembler.on_timer(now_ns(self), time.monotonic()))

    def _emit(self, frames: list[AssembledFrame]) -> None:
        if self.stopped:
            return
        for frame in frames:
            self.scan_clock.frame(frame.stamp_ns)  # (a frame here is made from an edge taken)
            self.plant_clock.frame(frame.stamp_ns)
            self.check.frame(frame.stamp_ns, frame.values)
            self.frames.frame(now_ns(self), time.monotonic_ns())
            self._watch(frame.stamp_ns)  # the word on this scan goes out before its frame
            msg = frame_to_msg(self.catalog, frame.stamp_ns, self.sequence, frame.values, frame.quality, frame.age_s)
            self.frame_pub.publish(msg)
            self.sequence += 1

    def _readback_if_changed(self) -> None:
        """Once when a scan begins, once when its controllables are all in."""
        readback = self.assembler.readback(self.u_cols)
        if readback is None:
            return
        state = (readback.stamp_ns, readback.complete)
        if state == self.readback_state:
            return
        self.readback_state = state
        msg = frame_to_msg(
            self.catalog,
            readback.stamp_ns,
            self.sequence,
            readback.values,
            readback.quality,
            names=self.catalog.controllables,
        )
        self.check.read_back(Readback.of(readback.stamp_ns, readback.values, readback.quality))
        self.readback_pub.publish(msg)

    # --- who else is there ---------------------------------------------------------------------
    def _on_watch_timer(self) -> None:
        self._watch(self.check.latest_frame_ns)
        silent = self.frames.no_frames(now_ns(self), time.monotonic_ns())
        if silent and not self.no_frames_said:  # once each time frames stop
            self._say_no_frames(silent)
        self.no_frames_said = bool(silent)

    def _say_no_frames(self, silent: str) -> None:
        """Which of the DCS's tags have a publisher, and where else tags of those names are."""
        fed = sum(1 for topic in self.input_topics if self.count_publishers(topic) > 0)
        where = elsewhere([name for name, _ in self.get_topic_names_and_types()], self.input_topics)
        text = (
            f"no frames in namespace {self.get_namespace()}: {silent}; it listens on "
            f"{self.input_topics[0].rsplit('/', 1)[0]}/<signal> ({len(self.input_topics)} tags, {fed} with a publisher)"
        )
        if self.use_clock:
            text += f" and {self.resolve_topic_name('/clock')}"
        if where:
            text += f"; tags of those names are published under {', '.join(where)}"
        self.get_logger().warning(text)
        self.diag_pub.publish(diagnostics(self, WARN, text, now_ns(self), reason_code=int(ReasonCode.NO_FRAMES)))

    def _watch(self, scan_ns: int) -> None:
        """Every watched topic's publishers (asked only where the count is not one) and the graph's
        node names; the word goes out on controller/command_path."""
        found: list[Finding] = []
        for watched in self.watched:
            if self.count_publishers(watched.topic) > 1 or watched.writer != self.get_fully_qualified_name():
                writers = [
                    full_name(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(watched.topic)
                ]
                found += foreign_writers(watched.topic, writers, watched.writer)
        for topic in self.dcs_topics:
            if self.count_publishers(topic) > 1:
                writers = [full_name(i.node_namespace, i.node_name) for i in self.get_publishers_info_by_topic(topic)]
                found += second_writers(topic, writers)
        found += duplicate_nodes(self.get_node_names_and_namespaces(), self.get_namespace(), GRAPH_NODES)
        findings = tuple(dict.fromkeys(found))
        if findings != self.findings:
            for finding in findings:
                if finding not in self.findings:
                    self.get_logger().error(f"{finding.code.text}: {finding.text}")
            for finding in self.findings:
                if finding not in findings:
                    self.get_logger().info(f"gone: {finding.text}")
            if findings:
                text = "; ".join(f.text for f in findings)
                self.diag_pub.publish(diagnostics(self, ERROR, text, now_ns(self), reason_code=int(findings[0].code)))
        self.findings = findings
        self._report(scan_ns)

    def _report(self, scan_ns: int) -> None:
        cause = cause_of(self.findings)
        msg = CommandPath(
            clean=cause is None,
            reason_code=int(cause.code) if cause else 0,
            reason=cause.detail if cause else "",
            forwarded=self.forwarded,
            refused=self.refused,
            late=self.dropped_commands,
        )
        msg.header.stamp = time_msg(now_ns(self))
        msg.scan_stamp = time_msg(max(scan_ns, 0))
        if self.last_command is not None:
            answered, heartbeat, check = self.last_command
            msg.command_stamp, msg.command_heartbeat = time_msg(answered), heartbeat
            msg.command_code, msg.command_reason = int(check.code), check.detail
        self.path_pub.publish(msg)

    # --- commands ------------------------------------------------------------------------------
    def _on_command(self, msg: SetpointCommand) -> None:
        answers = stamp_ns(msg.source_stamp)
        check = self._verify(msg, answers)
        if check.ok:
            check = self.check.check(tuple(msg.names), msg.values, answers, int(msg.mode))
        self.last_command = (answers, int(msg.heartbeat), check)
        if not check.ok:
            self._refused(msg, answers, check)
            self._report(self.check.latest_frame_ns)
            return
        self.command_pub.publish(msg)  # whole and signed, for a DCS that takes it atomically
        self.answers_pub.publish(Float64(data=answers / NS_PER_S))  # first: it tells what the values answer
        for pub, value in zip(self.out_pubs, msg.values, strict=True):
            pub.publish(Float64(data=float(value)))
        self.heartbeat_pub.publish(Float64(data=float(msg.heartbeat)))
        self.forwarded += 1
        self._report(self.check.latest_frame_ns)

    def _verify(self, msg: SetpointCommand, answers: int) -> Check:
        if self.verifier is None:
            return Check(ReasonCode.COMMAND_UNSIGNED, "this bridge has no key to verify commands with")
        started = time.perf_counter()
        verdict = self.verifier.verify(
            tuple(msg.names),
            tuple(msg.values),
            answers,
            int(msg.heartbeat),
            int(msg.mode),
            int(getattr(msg, "sequence", 0)),
            bytes(getattr(msg, "signature", b"")),
        )
        if verdict.code is not ReasonCode.COMMAND_UNSIGNED:
            self.verify_s.append(time.perf_counter() - started)
        return Check(verdict.code, verdict.detail)

    def _refused(self, msg: SetpointCommand, answers: int, check: Check) -> None:
        late = check.code is ReasonCode.BRIDGE_LATE
        self.dropped_commands += late
        self.refused += not late
        current = self.assembler.current_scan_ns
        where = f"the plant is at {iso_from_ns(current)}" if current is not None else "no scan yet"
        text = f"command {msg.heartbeat} for the scan of {iso_from_ns(answers)} {check.code.text}"
        text += f" ({check.detail}; {where})" if check.detail else f" ({where})"
        if late:  # (rclpy's logger takes one severity per call site)
            self.get_logger().warning(text)
        else:
            self.get_logger().error(text)
        self.diag_pub.publish(
            diagnostics(
                self,
                WARN if late else ERROR,
                text,
                now_ns(self),
                heartbeat=msg.heartbeat,
                reason_code=int(check.code),
                forwarded=self.forwarded,
                refused=self.refused,
                dropped=self.dropped_commands,
            )
        )


def main(args: list[str] | None = None) -> int:
    return run(DcsBridgeNode, args)


if __name__ == "__main__":
    import sys

    sys.exit(main())
