"""The DCS bridge's own check of every command, before a single tag goes out: the last hop checks
again, with its own state, as a DCS checks what it takes.

The same logic as the controller's, in instances of its own: the setpoint gate
(``core.gate.SetpointGate``: finite values, bounds, move limits from the frame answered, from the
freshest read-back the bridge assembled and from the last command it forwarded; a command for a
scan the plant has left is late) and the QP's own sum rows and final check
(``core.qp.QPBuilder.verify``, with the identification's widened region for a command of mode
IDENTIFY, as the audit checks them). Its state is what the bridge itself assembled: the frames it
published (by stamp) and the read-back.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass

import numpy as np

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.gate import COMMANDING, GateInput, Mode, Readback, SetpointGate
from boiler_ctrl.core.identification import widened
from boiler_ctrl.core.qp import QPBuilder, TickProblem
from boiler_ctrl.core.reasons import LATE, ReasonCode
from boiler_ctrl.core.setup import ControllerSetup

FRAMES_KEPT = 8  # frames the bridge remembers (a command answers the latest, or it is late)


@dataclass(frozen=True)
class Check:
    code: ReasonCode  # FORWARDED, or why not
    detail: str = ""

    @property
    def ok(self) -> bool:
        return self.code is ReasonCode.FORWARDED


class FrameCheck:
    """The QP's final check of a command against the frame it answers: bounds, move limits and
    sums (configured, and the model's identified range; with mode IDENTIFY's widened region for a
    command of that mode). The limits depend on the frame alone, so the setpoint node, the bridge
    and the audit check a command in full without its prediction."""

    def __init__(self, setup: ControllerSetup, builder: QPBuilder, identify_builder: QPBuilder) -> None:
        self.setup, self.builder, self.identify_builder = setup, builder, identify_builder

    @classmethod
    def of(cls, setup: ControllerSetup) -> FrameCheck:
        catalog, config = setup.catalog, setup.config
        reach = config.identification.reach_moves * config.move_limits
        region = widened(setup.validity, catalog, reach) if setup.validity is not None else None
        return cls(
            setup,
            QPBuilder(catalog, config, setup.gain, setup.validity),
            QPBuilder(catalog, config, setup.gain, region),
        )

    def why(self, values: np.ndarray, frame: np.ndarray, mode: int) -> str:
        """'' when ``values`` pass against ``frame`` (catalog order); else what fails."""
        builder = self.identify_builder if mode == Mode.IDENTIFY else self.builder
        problem = TickProblem.limits_only(self.setup, frame)
        return builder.verify(np.asarray(values, dtype=float), problem, builder.bounds(problem))


class LastHopCheck:
    def __init__(self, setup: ControllerSetup, hold_ticks: int) -> None:
        self.setup = setup
        self.gate = SetpointGate(setup.limits, setup.catalog.tick_s, Mode.ON, hold_ticks)
        self.frame_check = FrameCheck.of(setup)
        self.frames: OrderedDict[int, np.ndarray] = OrderedDict()
        self.latest_frame_ns = -1
        self.readback: Readback | None = None

    def frame(self, stamp_ns: int, values: np.ndarray) -> None:
        """A frame the bridge published (catalog order)."""
        self.frames[stamp_ns] = np.array(values, dtype=float)
        self.latest_frame_ns = max(self.latest_frame_ns, stamp_ns)
        while len(self.frames) > FRAMES_KEPT:
            self.frames.popitem(last=False)

    def read_back(self, readback: Readback) -> None:
        if self.readback is None or readback.stamp_ns >= self.readback.stamp_ns:
            self.readback = readback

    def check(self, names: tuple[str, ...], values: np.ndarray, answers_ns: int, mode: int) -> Check:
        """Whether the command may go out; when it may, the gate takes it as the last one sent."""
        catalog = self.setup.catalog
        values = np.asarray(values, dtype=float)
        if names != catalog.controllables or values.shape != (len(catalog.controllables),):
            return Check(ReasonCode.COMMAND_MALFORMED, f"{len(names)} names, {values.size} values")
        if mode not in {int(m) for m in COMMANDING}:
            return Check(ReasonCode.NOT_COMMANDING, f"mode {mode}")
        frame = self.frames.get(answers_ns)
        if frame is None:
            if answers_ns < self.latest_frame_ns:
                return Check(ReasonCode.BRIDGE_LATE, "it answers a scan older than the latest frame")
            return Check(ReasonCode.BRIDGE_NO_SCAN, "no frame of that scan was published")
        why = self.frame_check.why(values, frame, mode)
        if why:
            return Check(ReasonCode.BRIDGE_LIMITS, why)
        decision = self.gate.decide(
            GateInput(
                answers_ns,
                values,
                True,
                ReasonCode.COMMANDED,
                "",
                self.latest_frame_ns,
                frame[self.setup.u_cols],
                self.readback,
            )
        )
        if decision.publish:
            return Check(ReasonCode.FORWARDED)
        if decision.code in LATE:
            return Check(ReasonCode.BRIDGE_LATE, decision.reason)
        return Check(ReasonCode.BRIDGE_LIMITS, decision.reason)


def beyond_the_plant(catalog: Catalog, command: np.ndarray, u_plant: np.ndarray | None) -> str:
    """What keeps a plant (the twin, with no bridge before it) from taking ``command``: outside the
    controllables' bounds, or more than a move limit from where it is, ``u_plant`` (None: not yet
    known, bounds only); '' when neither."""
    names, low, high = catalog.controllables, catalog.controllable_lower, catalog.controllable_upper
    command = np.asarray(command, dtype=float)
    out = np.flatnonzero(~((command >= low) & (command <= high)))
    if out.size:
        j = int(out[0])
        return f"{names[j]} {command[j]:g} outside its bounds [{low[j]:g}, {high[j]:g}]"
    if u_plant is None:
        return ""
    over = np.abs(command - u_plant) / catalog.max_move_per_tick
    j = int(np.argmax(over))
    if over[j] > 1.0 + 1e-9:
        moved = command[j] - u_plant[j]
        return f"{names[j]} moves {moved:+g} from the plant's {u_plant[j]:g} ({over[j]:.2f} move limits)"
    return ""
