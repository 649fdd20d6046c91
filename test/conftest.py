"""Shared fixtures. Every test run keeps DDS discovery on this machine, in a domain of its own."""

from __future__ import annotations

import contextlib
import os
import shutil
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import pytest
import yaml

from boiler_ctrl.core.catalog import Catalog, catalog_from_document, load_catalog

os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(os.getpid() % 100 + 1))
# pytest-xdist runs the suite in worker processes (gw0, gw1, ...): each gets a domain of its own, so
# that one worker's nodes are never another's participants (the graph tests name every stranger).
# Fast DDS maps a domain to UDP ports only up to 232.
_WORKER = os.environ.get("PYTEST_XDIST_WORKER", "")
if _WORKER.startswith("gw"):
    os.environ["ROS_DOMAIN_ID"] = str((int(os.environ["ROS_DOMAIN_ID"]) + int(_WORKER[2:])) % 232 + 1)

LEFTOVER_GRACE_S = 15.0  # a test's child processes get this long to exit after it


def pytest_report_header() -> list[str]:
    """What the machine has, so that a run that failed elsewhere says on what it ran."""
    import resource

    def free(path: str) -> str:
        try:
            return f"{shutil.disk_usage(path).free / 2**30:.1f} GiB free on {path}"
        except OSError as err:
            return f"{path}: {err}"

    soft, _ = resource.getrlimit(resource.RLIMIT_NOFILE)
    load = ", ".join(f"{x:.1f}" for x in os.getloadavg())
    return [
        f"boiler_ctrl: {os.cpu_count()} CPUs, load {load}; open files limit {soft}; ROS_DOMAIN_ID={os.environ['ROS_DOMAIN_ID']}",
        "boiler_ctrl: " + "; ".join(free(p) for p in (str(Path.cwd()), "/tmp", "/dev/shm")),
    ]


def _descendants(root: int) -> dict[int, str]:
    """Live (not zombie) descendant processes of ``root``: pid -> command line, from /proc."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / "stat").read_text()
        except OSError:
            continue
        fields = stat.rsplit(")", 1)[1].split()
        if fields[0] != "Z":
            parents[int(entry.name)] = int(fields[1])
    found: dict[int, str] = {}
    frontier = [root]
    while frontier:
        parent = frontier.pop()
        for pid, ppid in parents.items():
            if ppid == parent and pid not in found:
                try:
                    found[pid] = (Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()).strip()
                except OSError:
                    found[pid] = "?"
                frontier.append(pid)
    return found


@pytest.fixture(autouse=True)
def no_process_outlives_its_test() -> Iterator[None]:
    """A node or command a test started and left running would go on using CPU, disk and the
    test's ROS domain, and make every later test fail for reasons of its own: each test ends
    with no child process of the test run left, or the leftovers are killed and the test errs."""
    yield
    deadline = time.monotonic() + LEFTOVER_GRACE_S
    while (left := _descendants(os.getpid())) and time.monotonic() < deadline:
        time.sleep(0.2)
    if left:
        for pid in left:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)
        pytest.fail(f"processes outlived the test and were killed: {left}", pytrace=False)


@pytest.fixture(scope="session")
def catalog() -> Catalog:
    return load_catalog()


def small_catalog_document(zones: int = 4, feeders: int = 8, throttles: int = 6) -> dict[str, Any]:
    """A catalog of a smaller plant, with other counts than the default one."""
    signals: list[dict[str, Any]] = []
    for i in range(zones):
        signals.append(
            {"name": f"zone_{i}_t", "unit": "degC", "role": "target", "valid": [400, 1800], "kind": "zone_temperature"}
        )
    for side in ("a", "b"):
        signals.append({"name": f"o2_{side}", "unit": "pct", "role": "target", "valid": [0, 21], "kind": "flue_o2"})
    signals.append({"name": "gen_mw", "unit": "MW", "role": "measured", "valid": [0, 500], "kind": "load"})
    signals.append({"name": "coal_dem", "unit": "t/h", "role": "measured", "valid": [0, 300], "kind": "coal_demand"})
    signals.append({"name": "stack_nox", "unit": "mg/Nm3", "role": "measured", "valid": [0, 2500], "kind": "nox"})
    for i in range(feeders):
        signals.append(
            {
                "name": f"feeder_{i}",
                "unit": "t/h",
                "role": "controllable",
                "valid": [0, 60],
                "bounds": [4, 40],
                "max_move_per_tick": 2.0,
                "kind": "coal_feed",
            }
        )
    for i in range(throttles):
        signals.append(
            {
                "name": f"damper_{i}",
                "unit": "pct",
                "role": "controllable",
                "valid": [0, 100],
                "bounds": [15, 95],
                "max_move_per_tick": 4.0,
                "kind": "air_throttle",
            }
        )
    return {
        "schema": "boiler_ctrl.catalog/1",
        "plant": "small-test-unit",
        "tick_s": 432,
        "signals": signals,
        "groups": {
            "zone_temperatures": [f"zone_{i}_t" for i in range(zones)],
            "flue_o2": ["o2_a", "o2_b"],
            "coal_feeders": [f"feeder_{i}" for i in range(feeders)],
            "air_throttles": [f"damper_{i}" for i in range(throttles)],
        },
    }


@pytest.fixture
def small_catalog() -> Catalog:
    return catalog_from_document(small_catalog_document(), source="small-test-unit")


@pytest.fixture
def write_yaml(tmp_path: Path):  # type: ignore[no-untyped-def]
    def write(document: Any, name: str = "doc.yaml") -> Path:
        path = tmp_path / name
        path.write_text(yaml.safe_dump(document, sort_keys=False), encoding="utf-8")
        return path

    return write


@pytest.fixture(scope="session")
def model_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A model trained on 10 days of the twin (type C, 2 lags), written as a model file."""
    from boiler_ctrl.core.features import DataType
    from boiler_ctrl.core.model import save_model
    from boiler_ctrl.core.training import fit_models, grid_search, split_rows
    from boiler_ctrl.twin.simulate import simulate_history

    catalog = load_catalog()
    history = simulate_history(catalog, 10, seed=31)
    train, val = split_rows(history, [0.8, 0.2])
    search = grid_search(history, catalog, DataType.C, train, val, lags_grid=(2,))
    model = fit_models(history, catalog, search, DataType.C, split_rows(history, [1.0])[0], source="twin seed 31")
    path = tmp_path_factory.mktemp("model") / "model.json"
    save_model(model, path)
    return path


@dataclass(frozen=True)
class Reidentified:
    """A model's life on the twin: trained on 10 days of history (``model_file``), a day of
    identification recorded with it, a model re-identified from both with a bounded step, and
    a run with that model recorded after."""

    catalog: Catalog
    previous: Any  # LinearModelSet
    model: Any
    model_path: Path
    identify_run: Path
    next_run: Path
    step: float
    history: Path  # the bag both models learned from


@pytest.fixture(scope="session")
def reidentified(model_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Reidentified:
    from boiler_ctrl.commands.cli import main as cli
    from boiler_ctrl.core.model import load_model
    from boiler_ctrl.io.bag import write_history_bag
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process
    from boiler_ctrl.twin.simulate import simulate_history

    catalog, step = load_catalog(), 0.1
    root = tmp_path_factory.mktemp("reidentified")
    bag = write_history_bag(root / "history", simulate_history(catalog, 10, seed=31))  # model_file's history
    identify = root / "identify"
    options = RunOptions(source="sim", models=model_file, days=1.5, seed=21, record=identify, mode="IDENTIFY")
    run_in_process(replace(options, start_day=12.0))
    out = root / "model2.json"
    args = ["train", "--bag", str(bag), "--recording", str(identify), "--previous", str(model_file), "--out", str(out)]
    assert cli([*args, "--lags", "2", "--max-region-step", str(step)]) == 0
    after = root / "after"
    run_in_process(replace(options, models=out, days=0.3, mode="ON", record=after, start_day=14.0))
    return Reidentified(catalog, load_model(model_file), load_model(out), out, identify, after, step, bag)
