"""Topic and type names of the graph: written here once, imported everywhere else."""

PLANT_FRAME = "/plant/frame"
READBACK = "/plant/readback"  # DCS: the controllables as the plant reports them now, per scan
PREDICTION = "/controller/prediction"
SOLUTION = "/controller/solution"
SETPOINT = "/controller/setpoint"  # commands for the DCS, only in mode ON
DECISION = "/controller/decision"  # every tick: what was decided and why (commanded or not)
RUN_INFO = "/controller/run_info"
MODE = "/controller/mode"
DIAGNOSTICS = "/diagnostics"
CLOCK = "/clock"

MSG_PACKAGE = "boiler_ctrl_msgs"
PLANT_FRAME_TYPE = f"{MSG_PACKAGE}/msg/PlantFrame"
PREDICTION_TYPE = f"{MSG_PACKAGE}/msg/Prediction"
SOLUTION_TYPE = f"{MSG_PACKAGE}/msg/Solution"
SETPOINT_TYPE = f"{MSG_PACKAGE}/msg/SetpointCommand"
RUN_INFO_TYPE = f"{MSG_PACKAGE}/msg/RunInfo"
MODE_TYPE = f"{MSG_PACKAGE}/msg/ModeState"
