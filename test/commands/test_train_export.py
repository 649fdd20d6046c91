"""A historian export as a real unit writes it trains with no hand editing, and the training
report counts every row: semicolons and decimal commas, a time column with an empty header in
``%m/%d/%Y %H:%M`` local time, tag names with dashes mapped by the tag map, 10-minute steps in
short runs, rows out of order, repeated stamps, bad cells, typos and out-of-range values."""

from __future__ import annotations

import json
import subprocess
import sys
from datetime import UTC, datetime
from zoneinfo import ZoneInfo

import numpy as np
import pytest
import yaml

from boiler_ctrl.core.catalog import catalog_from_document
from test.conftest import small_catalog_document

TICK_S = 600
ZONE = "America/Chicago"  # January: no daylight-saving change inside the data


def _tag(name: str) -> str:
    return "1LDC-" + name.upper().replace("_", "-")


def _export(tmp_path, rng):  # type: ignore[no-untyped-def]
    """Write the export, the catalog and the tag map; return the paths and the exact counts."""
    document = small_catalog_document()
    document["tick_s"] = TICK_S
    catalog = catalog_from_document(document)
    (tmp_path / "catalog.yaml").write_text(yaml.safe_dump(document))
    (tmp_path / "tags.yaml").write_text(yaml.safe_dump({"historian": {n: _tag(n) for n in catalog.names}}))
    n_y, n_u = len(catalog.targets), len(catalog.controllables)
    u_cols, y_cols = catalog.columns(catalog.controllables), catalog.columns(catalog.targets)
    span = (catalog.valid_max - catalog.valid_min)[y_cols]
    gain = rng.normal(0, 1.0, (n_y, n_u)) * 0.002 * span[:, None]  # a few % of each target's range
    mid = (catalog.controllable_lower + catalog.controllable_upper) / 2
    middle = (catalog.valid_min + catalog.valid_max) / 2
    start = datetime(2019, 1, 7, 0, 0, tzinfo=UTC).timestamp()
    rows, stamps, t = [], [], 0
    for run_len in rng.integers(6, 40, 60):  # short runs of 10-minute rows, gaps between them
        u, state = mid.copy(), np.zeros(n_y)
        for _ in range(int(run_len)):
            u = np.clip(u + rng.normal(0, 0.5, n_u), catalog.controllable_lower, catalog.controllable_upper)
            state = 0.8 * state + 0.2 * (gain @ (u - mid)) + rng.normal(0, 0.002, n_y) * span
            values = middle.copy()
            values[u_cols], values[y_cols] = u, middle[y_cols] + state
            rows.append(values)
            stamps.append(start + t * TICK_S)
            t += 1
        t += int(rng.integers(2, 6))  # the gap
    n = len(rows)
    cells = [[f"{v:.4f}".replace(".", ",") for v in row] for row in rows]
    bad_rows = rng.choice(n, 25, replace=False)
    for i in bad_rows[:15]:
        cells[i][int(rng.integers(0, len(catalog.names)))] = "Bad"
    for i in bad_rows[15:20]:
        cells[i][int(rng.integers(0, len(catalog.names)))] = "12,3x"  # a typo
    for i in bad_rows[20:]:
        cells[i][catalog.names.index("o2_a")] = "55,0"  # outside the valid 0-21 %
    local = ZoneInfo(ZONE)
    times = [datetime.fromtimestamp(s, tz=local).strftime("%m/%d/%Y %H:%M") for s in stamps]
    lines = [[times[i], *cells[i]] for i in range(n)]
    duplicates = [list(lines[i]) for i in rng.choice(n, 30, replace=False)]
    body = lines + duplicates
    order = rng.permutation(len(body))
    header = ["", "COMMENT-COL", *(_tag(name) for name in catalog.names)]
    text = ";".join(header) + "\n" + "".join(";".join([body[i][0], "ok", *body[i][1:]]) + "\n" for i in order)
    (tmp_path / "export.csv").write_text(text)
    problems = np.full(n, -1)
    problems[bad_rows[:20]], problems[bad_rows[20:]] = 0, 1
    return catalog, n, len(duplicates), problems, np.asarray(stamps)


def _expected_used(problems: np.ndarray, stamps: np.ndarray, lags: int) -> int:
    """Rows with a complete window: lags + 2 good rows in a row, 600 s apart (the row predicted,
    the row of its controllables' lag 0, and the lags before)."""
    need = lags + 2
    used = 0
    for i in range(len(stamps)):
        window = range(i - need + 1, i + 1)
        if i - need + 1 < 0:
            continue
        if all(problems[j] < 0 for j in window) and all(stamps[j] - stamps[j - 1] == TICK_S for j in window[1:]):
            used += 1
    return used


@pytest.mark.parametrize("seed", [5])
def test_an_odd_export_trains_through_the_tag_map_with_exact_counts(tmp_path, seed):
    catalog, n, duplicates, problems, stamps = _export(tmp_path, np.random.default_rng(seed))
    out, report = tmp_path / "model.json", tmp_path / "report.json"
    command = [
        sys.executable, "-m", "boiler_ctrl.commands.cli", "train",
        "--csv", str(tmp_path / "export.csv"), "--catalog", str(tmp_path / "catalog.yaml"),
        "--tag-map", str(tmp_path / "tags.yaml"), "--time-column", "", "--time-format", "%m/%d/%Y %H:%M",
        "--timezone", ZONE, "--lags", "0", "1", "2", "--out", str(out), "--report", str(report),
    ]  # fmt: skip
    done = subprocess.run(command, check=False, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    result = json.loads(report.read_text())
    rows = result["rows"]
    assert rows["read"] == n + duplicates
    dropped = rows["dropped"]
    assert dropped["a timestamp repeated (the first row kept)"] == duplicates
    assert dropped["a cell that is not a number (marked bad, empty, a typo)"] == 20
    assert dropped["a value outside its valid range"] == 5
    used = _expected_used(problems, stamps, result["lags"])
    assert rows["used"] == used
    assert rows["read"] == rows["used"] + sum(dropped.values())
    cells = rows["bad_cells_by_signal"]  # where the bad cells were (one per bad row here)
    assert sum(cells["not_a_number"].values()) == 20 and cells["out_of_range"] == {"o2_a": 5}
    assert result["data_interval_s"] == TICK_S and result["tick_s"] == TICK_S
    assert set(result["targets"]) == set(catalog.targets)
    for name, target in result["targets"].items():
        assert target["beats_persistence"] == (target["validation_mse"] < target["persistence_mse"]), name
        assert target["validation_mse"] < target["persistence_mse"], (name, target)
    assert f"{n + duplicates} read, {used} used" in done.stdout
    model = json.loads(out.read_text())
    assert model["training"]["rows"] == rows


def test_a_tick_that_disagrees_with_the_data_names_both(tmp_path):
    _export(tmp_path, np.random.default_rng(6))
    document = yaml.safe_load((tmp_path / "catalog.yaml").read_text())
    document["tick_s"] = 432
    (tmp_path / "catalog.yaml").write_text(yaml.safe_dump(document))
    base = [
        sys.executable, "-m", "boiler_ctrl.commands.cli", "train",
        "--csv", str(tmp_path / "export.csv"), "--catalog", str(tmp_path / "catalog.yaml"),
        "--tag-map", str(tmp_path / "tags.yaml"), "--time-column", "", "--time-format", "%m/%d/%Y %H:%M",
        "--lags", "1", "--out", str(tmp_path / "m.json"),
    ]  # fmt: skip
    done = subprocess.run(base, check=False, capture_output=True, text=True, timeout=300)
    assert done.returncode != 0
    assert "every 600 s" in done.stderr and "tick is 432 s" in done.stderr, done.stderr
    assert not (tmp_path / "m.json").exists()
    resampled = subprocess.run([*base, "--resample"], check=False, capture_output=True, text=True, timeout=300)
    assert resampled.returncode == 0, resampled.stderr
    assert "resampled:" in resampled.stdout
