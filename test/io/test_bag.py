from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from rosbags.rosbag2 import Reader

from boiler_ctrl.core.errors import DataError, RecordingError
from boiler_ctrl.core.topics import PLANT_FRAME, PLANT_FRAME_TYPE
from boiler_ctrl.io.bag import read_history_bag, write_history_bag
from boiler_ctrl.io.msgtypes import typestore
from boiler_ctrl.twin.simulate import simulate_history


def _digest(folder: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_bag_round_trips_and_reads_with_rosbags_and_mcap(catalog, tmp_path):
    history = simulate_history(catalog, 0.5, seed=4)
    bag = write_history_bag(tmp_path / "hist", history)
    assert (bag / "metadata.yaml").is_file() and (bag / "hist.mcap").is_file()
    back = read_history_bag(bag, catalog)
    np.testing.assert_array_equal(back.stamps_ns, history.stamps_ns)
    np.testing.assert_array_equal(back.values, history.values)

    with Reader(bag) as reader:
        assert [c.topic for c in reader.connections] == ["/" + PLANT_FRAME]
        assert reader.message_count == len(history)
    with (bag / "hist.mcap").open("rb") as handle:
        reader = make_reader(handle)
        messages = list(reader.iter_messages())
    assert len(messages) == len(history)
    schema, channel, message = messages[3]
    assert schema.name == PLANT_FRAME_TYPE and channel.topic == "/" + PLANT_FRAME
    decoded = typestore().deserialize_cdr(message.data, PLANT_FRAME_TYPE)
    np.testing.assert_array_equal(decoded.values, history.values[3])
    assert message.log_time == history.stamps_ns[3]


def test_same_seed_gives_byte_identical_bags(catalog, tmp_path):
    for folder, seed in (("a", 9), ("b", 9), ("c", 10)):
        write_history_bag(tmp_path / folder / "hist", simulate_history(catalog, 0.5, seed=seed))
    a, b, c = (_digest(tmp_path / n / "hist") for n in "abc")
    assert a == b
    assert a["hist.mcap"] != c["hist.mcap"]


def test_existing_or_unwritable_output_is_refused_and_nothing_half_written(catalog, tmp_path):
    history = simulate_history(catalog, 0.1, seed=1)
    (tmp_path / "taken").mkdir()
    with pytest.raises(RecordingError, match="exists already"):
        write_history_bag(tmp_path / "taken", history)
    not_a_folder = tmp_path / "plain_file"
    not_a_folder.write_text("x")
    with pytest.raises(RecordingError, match="cannot write here"):
        write_history_bag(not_a_folder / "bag", history)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["plain_file", "taken"]


def test_interrupted_write_leaves_nothing_that_looks_complete(catalog, tmp_path):
    history = simulate_history(catalog, 0.2, seed=1)

    def explode(_: int) -> None:
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        write_history_bag(tmp_path / "bag", history, progress=explode)
    assert list(tmp_path.iterdir()) == []


def test_a_bag_for_another_catalog_is_refused(catalog, small_catalog, tmp_path):
    write_history_bag(tmp_path / "bag", simulate_history(catalog, 0.1, seed=1))
    with pytest.raises(DataError, match="does not carry the catalog's signals"):
        read_history_bag(tmp_path / "bag", small_catalog)
