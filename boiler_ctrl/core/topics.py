"""Topic, service and type names of the graph: written here once, imported everywhere else.

Every name is relative, so a graph started in a namespace (``boiler-ctrl run --namespace unit2``,
or ``--ros-args -r __ns:=/unit2``) has all of its topics and services under ``/unit2``, and
several units share one DDS domain without a message crossing. A recording keeps the full names;
readers take them back to these with :func:`relative`.
"""

PLANT_FRAME = "plant/frame"
READBACK = "plant/readback"  # DCS: the controllables as the plant reports them now, per scan
PREDICTION = "controller/prediction"
SOLUTION = "controller/solution"
SETPOINT = "controller/setpoint"  # commands for the DCS, only in mode ON
DECISION = "controller/decision"  # every tick: what was decided and why (commanded or not)
RUN_INFO = "controller/run_info"
MODE = "controller/mode"
RECORDED = "controller/recorded"  # the recorder: what is on disk, and whether it can record
COMMAND_PATH = "controller/command_path"  # the DCS bridge: who else is on the command path, and each command's fate
SET_MODE = "controller/set_mode"  # service
DIAGNOSTICS = "diagnostics"
CLOCK = "clock"  # the graph's plant clock; the ROS time source's /clock is remapped onto it
GRAPH_TOPICS = (
    PLANT_FRAME,
    READBACK,
    PREDICTION,
    SOLUTION,
    SETPOINT,
    DECISION,
    RUN_INFO,
    MODE,
    RECORDED,
    COMMAND_PATH,
    DIAGNOSTICS,
    CLOCK,
)


def relative(topic: str) -> str:
    """A recorded topic's graph name without its namespace (``/unit2/plant/frame`` -> ``plant/frame``);
    a name that is none of the graph's comes back as it is."""
    for name in GRAPH_TOPICS:
        if topic == "/" + name or topic == name or topic.endswith("/" + name):
            return name
    return topic


def clean_namespace(namespace: str) -> str:
    """``unit2``, ``/unit2`` or ``/plant/unit2/`` as a ROS namespace (``/unit2``); '' stays ''.
    Raises ValueError for a name ROS would refuse."""
    parts = [p for p in namespace.strip().split("/") if p]
    for part in parts:
        if not (part[0].isalpha() or part[0] == "_") or not all(c.isalnum() or c == "_" for c in part):
            raise ValueError(
                f"namespace {namespace!r}: each part must be letters, digits and '_', not starting with a digit"
            )
    return "/" + "/".join(parts) if parts else ""


MSG_PACKAGE = "boiler_ctrl_msgs"
PLANT_FRAME_TYPE = f"{MSG_PACKAGE}/msg/PlantFrame"
PREDICTION_TYPE = f"{MSG_PACKAGE}/msg/Prediction"
SOLUTION_TYPE = f"{MSG_PACKAGE}/msg/Solution"
SETPOINT_TYPE = f"{MSG_PACKAGE}/msg/SetpointCommand"
RUN_INFO_TYPE = f"{MSG_PACKAGE}/msg/RunInfo"
MODE_TYPE = f"{MSG_PACKAGE}/msg/ModeState"
RECORDER_STATE_TYPE = f"{MSG_PACKAGE}/msg/RecorderState"
COMMAND_PATH_TYPE = f"{MSG_PACKAGE}/msg/CommandPath"
