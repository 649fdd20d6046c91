"""``boiler-ctrl plot RUN_DIR`` on a recording of another plant: the recording's own catalog, from
its attachments, without --catalog."""

from __future__ import annotations

import json

import pytest
import yaml

from boiler_ctrl.commands.cli import main as cli
from boiler_ctrl.io.recording import ATTACHMENT_CONFIG
from boiler_ctrl.twin import foreign as foreign_plant

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def foreign_recording(tmp_path_factory):  # type: ignore[no-untyped-def]
    """A plant that is not the twin: trained from its historian, then its history replayed through
    the graph and recorded."""
    root = tmp_path_factory.mktemp("foreign")
    for name, document in (
        ("catalog", foreign_plant.catalog_document()),
        ("controller", foreign_plant.config_document()),
    ):
        (root / f"{name}.yaml").write_text(yaml.safe_dump(document, sort_keys=False))
    foreign_plant.write_historian_csv(root / "history.csv", ticks=1500, seed=3)
    model = root / "model.json"
    train = ["train", "--csv", str(root / "history.csv"), "--catalog", str(root / "catalog.yaml"), "--lags", "2"]
    assert cli([*train, "--out", str(model)]) == 0
    run = ["run", "--source", "csv", "--csv", str(root / "history.csv"), "--models", str(model)]
    assert cli([*run, "--config", str(root / "controller.yaml"), "--record", str(root / "run"), "--ticks", "12"]) == 0
    return root / "run"


def test_plot_takes_a_recordings_own_catalog(foreign_recording, tmp_path, capsys):
    out = tmp_path / "run.png"
    assert cli(["plot", str(foreign_recording), "--out", str(out)]) == 0, capsys.readouterr().err
    assert out.read_bytes()[:8] == PNG
    signals = f"{foreign_plant.ZONES[0]},{foreign_plant.MILLS[0]}"  # the foreign plant's own names
    assert cli(["plot", str(foreign_recording), "--out", str(tmp_path / "two.png"), "--signals", signals]) == 0


def test_plot_with_the_wrong_catalog_given_says_which_signals_are_missing(foreign_recording, tmp_path, capsys):
    assert (
        cli(["plot", str(foreign_recording), "--catalog", "config/signals.yaml", "--out", str(tmp_path / "x.png")]) == 2
    )
    assert "does not carry the catalog's signals" in capsys.readouterr().err


def test_plot_refuses_a_recording_whose_attachments_do_not_hold(foreign_recording, tmp_path, capsys):
    from boiler_ctrl.io.mcap_scan import scan_mcap
    from boiler_ctrl.io.recording import Recorder, recording_files

    scan = scan_mcap(recording_files(foreign_recording)[0])
    documents = json.loads(scan.attachments[ATTACHMENT_CONFIG])
    documents["catalog"]["tick_s"] = "soon"
    broken = {**scan.attachments, ATTACHMENT_CONFIG: json.dumps(documents).encode()}
    run_dir = tmp_path / "broken"
    with Recorder(run_dir, broken, 0) as recorder:
        for m in scan.messages:
            recorder.write(m.topic, m.schema, m.log_time_ns, m.data)
    assert cli(["plot", str(run_dir), "--out", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "broken" in err and "give --catalog" in err, err
