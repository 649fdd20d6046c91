"""The history options every CSV reader shares (train, bench, plot, run --source csv and the
sensor-replay node): --ambiguous for local times at a clock change, --since/--until/--max-rows for
a window of a long export, --max-line-chars for the longest line read."""

from __future__ import annotations

import json
from datetime import datetime, timedelta

import pytest

from boiler_ctrl.commands.cli import build_parser, main
from boiler_ctrl.commands.common import csv_format_of
from boiler_ctrl.core.catalog import load_catalog
from boiler_ctrl.core.history import iso_from_ns, ns_from_iso
from boiler_ctrl.io.historian_csv import OUTSIDE_WINDOW, Ambiguous, write_history_csv
from boiler_ctrl.twin.simulate import simulate_history

ZONE = "America/New_York"


def _spring_export(path):  # type: ignore[no-untyped-def]
    """The twin's rows stamped with a wall clock that did not move forward on 2026-03-08: 02:00 to
    02:50 do not exist in New York."""
    catalog = load_catalog()
    history = simulate_history(catalog, 0.2, seed=3)
    start = datetime(2026, 3, 8, 0, 0)
    lines = ["timestamp," + ",".join(catalog.names)]
    for k, row in enumerate(history.values[:24]):
        lines.append((start + k * timedelta(minutes=10)).isoformat() + "," + ",".join(repr(float(v)) for v in row))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_plot_refuses_the_gap_and_reads_it_with_ambiguous(tmp_path, capsys):
    export = _spring_export(tmp_path / "spring.csv")
    args = ["plot", "--csv", str(export), "--timezone", ZONE, "--out", str(tmp_path / "p.png")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "6 rows at local times that do not exist in America/New_York" in err and "line 14" in err
    assert "--ambiguous" in err and not (tmp_path / "p.png").exists()
    assert main([*args, "--ambiguous", "later"]) == 0
    assert (tmp_path / "p.png").stat().st_size > 0


def test_train_reads_only_the_window_and_reports_what_it_left(tmp_path, capsys):
    catalog = load_catalog()
    history = simulate_history(catalog, 4, seed=3)
    export = write_history_csv(tmp_path / "h.csv", history)
    since, until = iso_from_ns(int(history.stamps_ns[100])), iso_from_ns(int(history.stamps_ns[700]))
    report = tmp_path / "report.json"
    command = ["train", "--csv", str(export), "--since", since, "--until", until, "--lags", "1"]
    assert main([*command, "--out", str(tmp_path / "m.json"), "--report", str(report)]) == 0
    rows = json.loads(report.read_text())["rows"]
    assert rows["read"] == len(history)
    assert rows["dropped"][OUTSIDE_WINDOW] == len(history) - 600
    assert f"from {since} to {iso_from_ns(int(history.stamps_ns[699]))}" in capsys.readouterr().out


def test_the_window_options_refuse_what_they_cannot_mean(tmp_path, capsys):
    export = _spring_export(tmp_path / "spring.csv")
    out = ["--out", str(tmp_path / "p.png")]
    assert main(["plot", "--csv", str(export), "--timezone", ZONE, "--since", "2026-03-08T02:30", *out]) == 2
    assert "--since '2026-03-08T02:30' does not exist in America/New_York" in capsys.readouterr().err
    assert main(["plot", "--csv", str(export), "--since", "yesterday", *out]) == 2
    assert "--since 'yesterday'" in capsys.readouterr().err
    assert main(["plot", "--csv", str(export), "--since", "2026-03-09", "--until", "2026-03-08", *out]) == 2
    assert "--until" in capsys.readouterr().err
    simulate = ["simulate", "--days", "0.2", "--out", str(tmp_path / "bag")]
    assert main(simulate) == 0
    capsys.readouterr()
    assert main(["plot", str(tmp_path / "bag"), "--max-rows", "10", *out]) == 2
    err = capsys.readouterr().err
    assert "--max-rows" in err and "--csv" in err


def test_since_without_an_offset_is_in_the_exports_zone():
    args = build_parser().parse_args(
        ["plot", "--csv", "x.csv", "--out", "p.png", "--timezone", ZONE, "--since", "2026-07-01T00:00"]
    )
    fmt = csv_format_of(args, None)
    assert fmt.since_ns == ns_from_iso("2026-07-01T04:00:00Z") and fmt.until_ns is None
    assert fmt.ambiguous is Ambiguous.REFUSE


def test_run_hands_every_csv_option_to_the_sensor_replay_node(tmp_path):
    from boiler_ctrl.nodes.options import RunOptions, node_parameters
    from boiler_ctrl.nodes.parameters import check_parameters
    from boiler_ctrl.nodes.parameters import csv_format_of as node_csv_format

    options = [
        "run", "--source", "csv", "--csv", "x.csv", "--models", "m.json", "--timezone", ZONE,
        "--ambiguous", "infer", "--since", "2026-03-01T00:00:00Z", "--until", "2026-04-01T00:00:00-04:00",
        "--max-rows", "5000", "--max-line-chars", "4096", "--time-format", "%m/%d/%Y %H:%M",
    ]  # fmt: skip
    fmt = csv_format_of(build_parser().parse_args(options), None)
    run = RunOptions(source="csv", csv=tmp_path / "x.csv", models=tmp_path / "m.json", csv_format=fmt)
    csv_params = {k: v for k, v in node_parameters(run)["sensor_replay"].items() if k.startswith("csv_")}
    checked = check_parameters("sensor_replay", csv_params, "test")  # the node's declared types and ranges
    assert node_csv_format(checked, {}) == fmt
    assert fmt.ambiguous is Ambiguous.INFER and fmt.max_rows == 5000 and fmt.max_line_chars == 4096
    assert fmt.until_ns == ns_from_iso("2026-04-01T04:00:00Z")


def test_run_source_csv_refuses_the_gap_before_any_node_starts(model_file, tmp_path, capsys):
    export = _spring_export(tmp_path / "spring.csv")
    record = tmp_path / "run"
    args = ["run", "--source", "csv", "--csv", str(export), "--models", str(model_file), "--record", str(record)]
    assert main([*args, "--timezone", ZONE]) == 2
    err = capsys.readouterr().err
    assert "spring.csv: 6 rows at local times that do not exist in America/New_York" in err
    assert not record.exists()


def test_the_help_says_what_each_ambiguous_choice_does(capsys):
    with pytest.raises(SystemExit):
        main(["train", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for choice in ("refuse", "earlier", "later", "infer"):
        assert choice in text
    assert "02:30" in text  # what earlier and later make of a time in the gap
