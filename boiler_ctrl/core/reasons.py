"""Why a tick came out as it did: one code per outcome of each stage, with its prose beside it.

Codes travel in every prediction, solution, decision and mode message (``reason_code``), so the
audit, the twin and the tests compare facts, not substrings of sentences; the ``reason`` text
beside a code adds the detail (which signal, by how much). The numbers are recorded: never reuse
or renumber one. Recordings made before the codes existed carry 0 (``UNSPECIFIED``).
"""

from __future__ import annotations

import enum


class ReasonCode(enum.IntEnum):
    """1xx observe (the frame and the prediction), 2xx solve, 3xx decide, 4xx why the mode is what
    it is (410-449: HOLD for what the controller observes of its surroundings), 5xx what the DCS
    bridge did with a command; :attr:`text` says each in words."""

    UNSPECIFIED = 0

    PREDICTED = 100
    WINDOW_FILLING = 101
    UNIT_NOT_RUNNING = 102
    INPUT_DEGRADED = 103
    INPUT_SHED = 104
    INPUT_RECOVERING = 105
    FRAME_REFUSED = 106

    OPTIMUM = 200
    NO_PREDICTION = 201
    NO_FRAME = 202
    PREDICTION_REFUSED = 203
    INVALID_INPUT = 204
    NO_ROOM = 205
    INFEASIBLE = 206
    MAX_ITER = 207
    TIME_LIMIT = 208
    SOLVER_ERROR = 209
    INACCURATE = 210
    CHECK_FAILED = 211

    COMMANDED = 300
    MODE_OFF = 301
    ADVISORY = 302
    HOLD = 303
    LATE_OLDER_FRAME = 304
    LATE_PLANT_MOVED_ON = 305
    FALLBACK = 306
    FINAL_CHECK_FAILED = 307
    NO_FRAME_SEEN = 308
    NAMES_DIFFER = 309
    ALREADY_COMMANDED = 310
    TEST_MOVE_OUT_OF_MODE = 311

    ACTIVATED = 400
    OPERATOR_REQUEST = 401
    INPUTS_GOOD = 402

    FOREIGN_PUBLISHER = 410
    DUPLICATE_NODE = 411
    PLANT_NOT_FOLLOWING = 412
    NO_FRAMES = 413
    RECORDING_FAILED = 414
    RECORDER_NOT_READY = 415
    COMMAND_PATH_UNVERIFIED = 416
    HOLD_CLEARED = 417
    NO_COMMAND_KEY = 418
    LINK_FORGED = 419
    CLOCK_REFUSED = 420

    FORWARDED = 500
    COMMAND_UNSIGNED = 501
    SIGNATURE_INVALID = 502
    COMMAND_REPLAYED = 503
    COMMAND_OUT_OF_ORDER = 504
    COMMAND_MALFORMED = 505
    BRIDGE_LIMITS = 506
    BRIDGE_LATE = 507
    BRIDGE_NO_SCAN = 508
    NOT_COMMANDING = 509

    @property
    def text(self) -> str:
        """The code in words (the prose a reason starts with)."""
        return _TEXT[self]


_TEXT = {
    ReasonCode.UNSPECIFIED: "no reason code (recorded before codes existed)",
    ReasonCode.PREDICTED: "predicted",
    ReasonCode.WINDOW_FILLING: "lag window filling",
    ReasonCode.UNIT_NOT_RUNNING: "unit not running (controllables outside their operating envelope)",
    ReasonCode.INPUT_DEGRADED: "input bad, tick dropped",
    ReasonCode.INPUT_SHED: "critical input bad for too long",
    ReasonCode.INPUT_RECOVERING: "recovering from bad input",
    ReasonCode.FRAME_REFUSED: "frame refused",
    ReasonCode.OPTIMUM: "optimum",
    ReasonCode.NO_PREDICTION: "no prediction",
    ReasonCode.NO_FRAME: "no frame for the prediction's stamp",
    ReasonCode.PREDICTION_REFUSED: "prediction refused",
    ReasonCode.INVALID_INPUT: "non-finite prediction offset, current values or sum target",
    ReasonCode.NO_ROOM: "bounds and move limits leave no room",
    ReasonCode.INFEASIBLE: "OSQP: infeasible",
    ReasonCode.MAX_ITER: "OSQP: maximum iterations reached",
    ReasonCode.TIME_LIMIT: "OSQP: time limit reached",
    ReasonCode.SOLVER_ERROR: "OSQP raised an error",
    ReasonCode.INACCURATE: "solved inaccurately",
    ReasonCode.CHECK_FAILED: "solution failed the final check",
    ReasonCode.COMMANDED: "commanded",
    ReasonCode.MODE_OFF: "mode OFF",
    ReasonCode.ADVISORY: "advisory: solution shown, not commanded",
    ReasonCode.HOLD: "HOLD",
    ReasonCode.LATE_OLDER_FRAME: "late: the solution answers an older frame than the latest",
    ReasonCode.LATE_PLANT_MOVED_ON: "late: the plant moved on to a newer scan before this decision",
    ReasonCode.FALLBACK: "optimizer fallback",
    ReasonCode.FINAL_CHECK_FAILED: "final check failed",
    ReasonCode.NO_FRAME_SEEN: "no frame seen yet",
    ReasonCode.NAMES_DIFFER: "solution names differ from the catalog's controllables",
    ReasonCode.ALREADY_COMMANDED: "a command for this scan (or a later one) went out already",
    ReasonCode.TEST_MOVE_OUT_OF_MODE: "the solution carries a test move, and the mode is not IDENTIFY",
    ReasonCode.ACTIVATED: "at activation",
    ReasonCode.OPERATOR_REQUEST: "requested by an operator",
    ReasonCode.INPUTS_GOOD: "inputs good again",
    ReasonCode.FOREIGN_PUBLISHER: "another participant publishes on the command path",
    ReasonCode.DUPLICATE_NODE: "another node has the name of one of the graph's nodes",
    ReasonCode.PLANT_NOT_FOLLOWING: "the plant does not follow the commands",
    ReasonCode.NO_FRAMES: "no frames",
    ReasonCode.RECORDING_FAILED: "recording failed",
    ReasonCode.RECORDER_NOT_READY: "the recorder is not recording yet",
    ReasonCode.COMMAND_PATH_UNVERIFIED: "command path not verified",
    ReasonCode.HOLD_CLEARED: "the cause of HOLD is gone",
    ReasonCode.NO_COMMAND_KEY: "no command key: commands cannot be signed",
    ReasonCode.LINK_FORGED: "a prediction or solution not signed by the controller came in",
    ReasonCode.CLOCK_REFUSED: "a plant clock edge that is not the plant's next scan was refused",
    ReasonCode.FORWARDED: "forwarded to the DCS",
    ReasonCode.COMMAND_UNSIGNED: "refused: the command is not signed",
    ReasonCode.SIGNATURE_INVALID: "refused: the signature is not the controller's",
    ReasonCode.COMMAND_REPLAYED: "refused: a command already forwarded (replayed)",
    ReasonCode.COMMAND_OUT_OF_ORDER: "refused: older than a command already forwarded (out of order)",
    ReasonCode.COMMAND_MALFORMED: "refused: names, count or values are not the controllables'",
    ReasonCode.BRIDGE_LIMITS: "refused: outside bounds, move limits or sums at the bridge",
    ReasonCode.BRIDGE_LATE: "not forwarded: the plant left the scan the command answers",
    ReasonCode.BRIDGE_NO_SCAN: "refused: the bridge has not assembled the scan the command answers",
    ReasonCode.NOT_COMMANDING: "refused: the command's mode does not command",
}

# refusals for timing: when messages came cannot be re-derived by an audit, so holding is accepted
LATE = frozenset({ReasonCode.LATE_OLDER_FRAME, ReasonCode.LATE_PLANT_MOVED_ON})
# HOLD for what the setpoint node observed around it (other participants, the plant's read-back,
# frames arriving, the recorder, the bridge): facts of the network, not of the recorded ticks, so
# an audit cannot re-derive them; holding (publishing nothing) is accepted, as for LATE
OBSERVED_HOLDS = frozenset(
    {
        ReasonCode.FOREIGN_PUBLISHER,
        ReasonCode.DUPLICATE_NODE,
        ReasonCode.PLANT_NOT_FOLLOWING,
        ReasonCode.NO_FRAMES,
        ReasonCode.RECORDING_FAILED,
        ReasonCode.RECORDER_NOT_READY,
        ReasonCode.COMMAND_PATH_UNVERIFIED,
        ReasonCode.NO_COMMAND_KEY,
        ReasonCode.LINK_FORGED,
    }
)
# the bridge's refusals of a command that is not the controller's own (an intruder's, or a copy)
NOT_OURS = frozenset(
    {
        ReasonCode.COMMAND_UNSIGNED,
        ReasonCode.SIGNATURE_INVALID,
        ReasonCode.COMMAND_REPLAYED,
        ReasonCode.COMMAND_OUT_OF_ORDER,
        ReasonCode.COMMAND_MALFORMED,
    }
)
# a solver that gave up on a tick (a replay without a wall-clock limit may well solve it)
SOLVER_GAVE_UP = frozenset({ReasonCode.MAX_ITER, ReasonCode.TIME_LIMIT, ReasonCode.SOLVER_ERROR})


def code_of(value: object) -> ReasonCode:
    """A recorded ``reason_code`` (absent in older recordings: UNSPECIFIED); an unknown number
    is UNSPECIFIED too, never an exception."""
    try:
        return ReasonCode(int(value))  # type: ignore[call-overload]
    except (TypeError, ValueError):
        return ReasonCode.UNSPECIFIED


def reason_text(code: ReasonCode, detail: str = "") -> str:
    """The prose of a reason: the code in words, then the detail."""
    return f"{code.text}: {detail}" if detail else code.text
