from __future__ import annotations

import json

import numpy as np
import pytest

from boiler_ctrl.core.errors import ModelError
from boiler_ctrl.core.features import DataType
from boiler_ctrl.core.model import load_model, save_model
from boiler_ctrl.core.training import fit_models, grid_search, split_rows
from boiler_ctrl.twin.simulate import simulate_history


@pytest.fixture(scope="module")
def trained(catalog, tmp_path_factory):  # type: ignore[no-untyped-def]
    history = simulate_history(catalog, 4, seed=2)
    train, val = split_rows(history, [0.8, 0.2])
    search = grid_search(history, catalog, DataType.C, train, val, lags_grid=(1,))
    model = fit_models(history, catalog, search, DataType.C, train, source="twin seed 2")
    path = tmp_path_factory.mktemp("model") / "model.json"
    save_model(model, path)
    return model, path, history


def test_model_file_round_trips_and_is_plain_json(trained, catalog):
    model, path, _ = trained
    document = json.loads(path.read_text())
    assert document["schema"] == "boiler_ctrl.model/2"
    assert document["catalog"]["sha256"] == catalog.sha256
    assert len(document["features"]) == len(model.layout.names)
    assert {"window_start", "window_end", "rows"} <= set(document["training"])
    assert {"mse", "mape_pct"} <= set(document["targets"][0]["validation"])
    back = load_model(path, catalog)
    np.testing.assert_array_equal(back.weights, model.weights)
    assert back.sha256 == model.sha256 == document["sha256"]


def test_tampered_model_is_refused(trained, tmp_path):
    _, path, _ = trained
    document = json.loads(path.read_text())
    document["targets"][0]["weights"][0] += 1e-6
    bad = tmp_path / "tampered.json"
    bad.write_text(json.dumps(document))
    with pytest.raises(ModelError, match=r"tampered\.json: content hash mismatch"):
        load_model(bad)


def test_model_for_another_catalog_is_refused(trained, small_catalog):
    _, path, _ = trained
    with pytest.raises(ModelError, match="trained for another catalog"):
        load_model(path, small_catalog)


@pytest.mark.parametrize(
    ("text", "pattern"),
    [
        ("{", "not valid JSON"),
        ('{"schema": "x"}', "not a boiler_ctrl model file"),
        ("[1]", "not a boiler_ctrl model file"),
    ],
)
def test_corrupt_model_files_are_refused(text, pattern, tmp_path):
    path = tmp_path / "m.json"
    path.write_text(text)
    with pytest.raises(ModelError, match=pattern):
        load_model(path)


def test_missing_model_file_is_named(tmp_path):
    with pytest.raises(ModelError, match=r"nope\.json: cannot read the model file"):
        load_model(tmp_path / "nope.json")
