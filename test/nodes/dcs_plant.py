"""The plant of ``boiler_ctrl/twin/foreign.py`` behind a DCS, in a process of its own: served tag by tag
by ``boiler_ctrl.nodes.dcs_sim`` on the tags its map names, knowing nothing of the controller.

Run: ``python dcs_plant.py TICKS SEED TAG_MAP.yaml REPORT.json`` (the report as ``dcs_sim`` writes it).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from boiler_ctrl.core.tagmap import load_tag_map
from boiler_ctrl.nodes.dcs_sim import DcsTiming, serve
from boiler_ctrl.twin import foreign as foreign_plant


def main() -> int:
    ticks, seed, tag_map, report = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], Path(sys.argv[4])
    names, controllables = foreign_plant.names(), foreign_plant.MILLS + foreign_plant.DAMPERS
    tags = load_tag_map(tag_map, names, controllables)
    timing = DcsTiming(trickle_ms=2.0, command_window_s=1.0, wait_for_controller=True, seed=seed)
    result = serve(foreign_plant.ForeignPlant(seed).step, names, controllables, tags, ticks, timing)
    report.write_text(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
