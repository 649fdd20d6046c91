"""Every file the controller reads, refused cleanly when bad: a message naming the file and what is
wrong, exit 2, never a traceback, and in bounded time and memory (a YAML alias bomb or a huge file
is refused before it is expanded or read).

Each case writes one bad file beside good ones and runs the command a plant engineer would run;
the cases that could blow up memory run in a subprocess under a memory limit.
"""

from __future__ import annotations

import json
import os
import resource
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from boiler_ctrl.commands.cli import main as cli
from boiler_ctrl.core.hashing import sha256_json
from boiler_ctrl.core.paths import config_dir

BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{chr(98 + i)}: &{chr(98 + i)} [*{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}, *{chr(97 + i)}]\n"
    for i in range(9)
)  # a few hundred bytes that expand to 9**10 strings


@dataclass(frozen=True)
class Case:
    name: str
    file: str  # model | config | catalog | params | tagmap
    make: Callable[[Path, Path], str]  # (good copy of the file, model file) -> the bad file's text
    expected: tuple[str, ...]  # words the message must hold (the file's name is always checked)
    isolated: bool = False  # run in a subprocess under a memory limit


def _model(transform: Callable[[dict[str, Any]], None], rehash: bool = True) -> Callable[[Path, Path], str]:
    def make(good: Path, _model_file: Path) -> str:
        document = json.loads(good.read_text())
        transform(document)
        if rehash:
            document.pop("sha256", None)
            document["sha256"] = sha256_json(document)
        return json.dumps(document)

    return make


def _text(transform: Callable[[str], str]) -> Callable[[Path, Path], str]:
    return lambda good, _model_file: transform(good.read_text())


def _yaml(transform: Callable[[dict[str, Any]], None]) -> Callable[[Path, Path], str]:
    def make(good: Path, _model_file: Path) -> str:
        document = yaml.safe_load(good.read_text()) or {}
        transform(document)
        return yaml.safe_dump(document, sort_keys=False)

    return make


def _set(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def transform(document: dict[str, Any]) -> None:
        *parents, last = path.split(".")
        node: Any = document
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node.setdefault(key, {})
        if isinstance(node, list):
            node[int(last)] = value
        else:
            node[last] = value

    return transform


def _first_weight(value: str) -> Callable[[str], str]:
    return lambda text: text.replace('"weights": [', f'"weights": [{value}, ', 1)


def _invert_validity(document: dict[str, Any]) -> None:
    first = next(iter(document["validity"]["controllables"]))
    low, high = document["validity"]["controllables"][first]
    document["validity"]["controllables"][first] = [high, low]


def _empty_group_sum(document: dict[str, Any]) -> None:
    group = next(iter(document["validity"]["group_sums"]))
    document["validity"]["group_sums"][group] = [1e6, 1e6 + 1]  # nothing the bounds allow


def _widen_move(document: dict[str, Any]) -> None:
    document.setdefault("constraints", {})["move_limits"] = {"coal_feed_01_tph": 50.0}


CASES = [
    # the model file
    Case("NaN in the model", "model", _text(_first_weight("NaN")), ("NaN",)),
    Case(
        "Infinity in the model",
        "model",
        _text(lambda t: t.replace('"intercept": ', '"intercept": Infinity, "x": ', 1)),
        ("Infinity",),
    ),
    Case("deeply nested JSON", "model", lambda g, m: "[" * 200_000 + "]" * 200_000, ("nested",)),
    Case(
        "an absurd coefficient",
        "model",
        _model(lambda d: d["targets"][0]["weights"].__setitem__(0, 1e308)),
        ("targets[0]", "weights"),
    ),
    Case("negative lags", "model", _model(_set("lags", -3)), ("lags",)),
    Case("a binary model file", "model", lambda g, m: bytes(range(256)).decode("latin-1") * 40, ("not",)),
    Case("an empty model file", "model", lambda g, m: "", ("not valid JSON",)),
    Case("a truncated model file", "model", _text(lambda t: t[: len(t) // 2]), ("not valid JSON",)),
    Case(
        "weights that are text",
        "model",
        _model(lambda d: d["targets"][0].__setitem__("weights", ["a"] * 3)),
        ("targets[0]",),
    ),
    Case("an inverted validity region", "model", _model(_invert_validity), ("validity",)),
    Case("an empty validity region", "model", _model(_empty_group_sum), ("validity",)),
    Case("the model as a list", "model", lambda g, m: "[1, 2, 3]", ("not a boiler_ctrl model",)),
    # the controller configuration
    Case("an alias bomb in the configuration", "config", lambda g, m: BOMB, ("alias",), isolated=True),
    Case(
        "a huge configuration", "config", _text(lambda t: t + "# padding\n" * 2_000_000), ("too large",), isolated=True
    ),
    Case(
        "a window of 1e13 ticks",
        "config",
        _yaml(_set("compensation_window", 10_000_000_000_000)),
        ("compensation_window",),
    ),
    Case("a window of 0", "config", _yaml(_set("compensation_window", 0)), ("compensation_window",)),
    Case("an unknown top-level key", "config", _yaml(_set("objectve", {})), ("unknown", "objectve")),
    Case("a move limit above the catalog's", "config", _yaml(_widen_move), ("move_limits", "coal_feed_01_tph")),
    Case("a NaN weight", "config", _text(lambda t: t.replace("weight: 1.0", "weight: .nan", 1)), ("weight",)),
    Case("an output limit as text", "config", _text(lambda t: t.replace("min: 2.0", "min: low", 1)), ("min",)),
    Case("max_iter of 0", "config", _yaml(_set("solver.max_iter", 0)), ("max_iter",)),
    Case(
        "a time limit as text",
        "config",
        _yaml(_set("solver.time_limit_fraction_of_tick", "fast")),
        ("time_limit_fraction_of_tick",),
    ),
    Case("the objective as a list", "config", _yaml(_set("objective", [1, 2])), ("objective",)),
    Case("a sum as a number", "config", _yaml(_set("constraints.sums", [3])), ("sums[0]",)),
    Case("a binary configuration", "config", lambda g, m: "\x00\x01\x02\xff" * 50, ("controller",)),
    Case("an unknown objective key", "config", _yaml(_set("objective.balanse", [])), ("balanse",)),
    Case("a negative move suppression", "config", _yaml(_set("objective.move_suppression", -1)), ("move_suppression",)),
    Case("a huge max_iter", "config", _yaml(_set("solver.max_iter", 10**12)), ("max_iter",)),
    # the signal catalog
    Case(
        "an alias bomb in the catalog's plant",
        "catalog",
        _text(lambda t: BOMB + t.replace("plant: paper-boiler-600mw", "plant: *j")),
        ("alias",),
        isolated=True,
    ),
    Case(
        "a 50 MB catalog", "catalog", _text(lambda t: t + "# " + "x" * 50_000_000 + "\n"), ("too large",), isolated=True
    ),
    Case("a tick of 0 s", "catalog", _yaml(_set("tick_s", 0)), ("tick_s",)),
    Case(
        "an infinite valid range",
        "catalog",
        _text(lambda t: t.replace("valid: [400, 1800]", "valid: [400, .inf]", 1)),
        ("valid",),
    ),
    Case(
        "inverted bounds", "catalog", _text(lambda t: t.replace("bounds: [5, 35]", "bounds: [35, 5]", 1)), ("bounds",)
    ),
    Case("a catalog as text", "catalog", lambda g, m: "just words\n", ("catalog",)),
    Case(
        "a move limit of 0",
        "catalog",
        _text(lambda t: t.replace("max_move_per_tick: 1.5", "max_move_per_tick: 0", 1)),
        ("max_move_per_tick",),
    ),
    # the node parameters (ros2 params file)
    Case("text for watchdog_s", "params", _yaml(_set("setpoint.ros__parameters.watchdog_s", "soon")), ("watchdog_s",)),
    Case("an unknown parameter", "params", _yaml(_set("setpoint.ros__parameters.watchdog", 3.0)), ("watchdog",)),
    Case(
        "watchdog_s out of range", "params", _yaml(_set("setpoint.ros__parameters.watchdog_s", -1.0)), ("watchdog_s",)
    ),
    Case("an unknown node", "params", _yaml(_set("setpiont.ros__parameters.mode", "ON")), ("setpiont",)),
    Case("a params file as a list", "params", lambda g, m: "- 1\n- 2\n", ("params",)),
    Case("an alias bomb in the params file", "params", lambda g, m: BOMB, ("alias",), isolated=True),
    Case(
        "a state save interval of 0",
        "params",
        _yaml(_set("predictor.ros__parameters.state_every_ticks", 0)),
        ("state_every_ticks",),
    ),
    # the DCS tag map
    Case("an unknown tag map key", "tagmap", lambda g, m: "inputs: {}\n", ("inputs",)),
    Case("a tag map 'in' as a list", "tagmap", lambda g, m: "in: [a, b]\n", ("'in'",)),
    Case("a tag for an unknown signal", "tagmap", lambda g, m: "in: {zone9: /x}\n", ("zone9",)),
    Case("an alias bomb in the tag map", "tagmap", lambda g, m: BOMB, ("alias",), isolated=True),
]
GOOD = {"config": "controller.yaml", "catalog": "signals.yaml", "params": "graph.params.yaml"}
OPTION = {"config": "--config", "catalog": "--catalog", "params": "--params", "tagmap": "--tag-map"}
MEMORY_LIMIT = 2 * 2**30


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY_LIMIT, MEMORY_LIMIT))


@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_a_bad_file_is_refused_with_a_message_naming_it(case, model_file, tmp_path, capsys):
    good = model_file if case.file == "model" else config_dir() / GOOD.get(case.file, "signals.yaml")
    bad = tmp_path / f"bad_{case.file}{'.json' if case.file == 'model' else '.yaml'}"
    bad.write_text(case.make(good, model_file), encoding="utf-8", errors="surrogateescape")
    source = ["--source", "dcs"] if case.file == "tagmap" else ["--source", "sim", "--days", "0.01"]
    files = (
        ["--models", str(bad)] if case.file == "model" else ["--models", str(model_file), OPTION[case.file], str(bad)]
    )
    args = ["run", *source, *files, "--record", str(tmp_path / "run")]
    if case.isolated:
        result = subprocess.run(
            [sys.executable, "-m", "boiler_ctrl.commands.cli", *args],
            capture_output=True,
            text=True,
            timeout=120,
            preexec_fn=_limit_memory,
            env=os.environ.copy(),
            check=False,
        )
        code, err = result.returncode, result.stderr
    else:
        code = cli(args)
        err = capsys.readouterr().err
    assert code == 2, err[-3000:]
    assert "Traceback" not in err, err[-3000:]
    assert bad.name in err, err[-3000:]
    for word in case.expected:
        assert word in err, err[-3000:]
    assert len(err) < 2000, err  # a message, not a screenful
    assert not (tmp_path / "run").exists()  # refused before anything was made
