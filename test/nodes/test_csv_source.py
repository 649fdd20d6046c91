"""``run --source csv`` replays an export as the historian wrote it: its format and its tag names
go to the sensor-replay node, and the recorded frames are the export's rows."""

from __future__ import annotations

import numpy as np
import yaml

from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.io.historian_csv import CsvFormat
from boiler_ctrl.io.run_reader import read_run
from boiler_ctrl.nodes.launcher import RunOptions, run_in_process
from boiler_ctrl.twin.simulate import simulate_history

TICKS = 12


def test_an_export_in_its_own_format_replays_through_the_graph(model_file, tmp_path):
    catalog = load_catalog()
    history = simulate_history(catalog, 0.2, seed=12)
    tags = {name: "U1:" + name.upper().replace("_", "-") for name in catalog.names}
    (tmp_path / "tags.yaml").write_text(yaml.safe_dump({"historian": tags}))
    header = ["TIME_MS", *(tags[n] for n in catalog.names)]
    lines = [";".join(header)]
    for stamp_ns, row in zip(history.stamps_ns.tolist(), history.values, strict=True):
        lines.append(";".join([str(stamp_ns // 1_000_000), *(repr(float(v)).replace(".", ",") for v in row)]))
    (tmp_path / "export.csv").write_text("\n".join(lines) + "\n")
    run_in_process(
        RunOptions(
            source="csv",
            csv=tmp_path / "export.csv",
            tag_map=tmp_path / "tags.yaml",
            csv_format=CsvFormat(time_column="TIME_MS", time_format="epoch_ms"),
            models=model_file,
            record=tmp_path / "run",
            mode="ADVISORY",
            ticks=TICKS,
            wall_limit_s=60.0,
        )
    )
    record = read_run(tmp_path / "run", catalog)
    assert len(record.frames) >= TICKS
    for stamp_ns, values in record.frames.items():
        row = int(np.searchsorted(history.stamps_ns, stamp_ns))
        assert history.stamps_ns[row] == stamp_ns
        np.testing.assert_allclose(values, history.values[row], rtol=1e-12)
