"""The two packages build with colcon as in a ROS 2 Jazzy workspace, and the install space runs.

The pinned Jazzy wheels in the venv stand in for a sourced Jazzy (AMENT_PREFIX_PATH and
CMAKE_PREFIX_PATH point at the venv), so this checks our packaging, not a Jazzy install.
"""

from __future__ import annotations

import os
import subprocess
import sys
from importlib.metadata import distribution
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
CONSOLE_SCRIPTS = sorted(e.name for e in distribution("boiler_ctrl").entry_points if e.group == "console_scripts")


@pytest.fixture(scope="module")
def install_space(tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("colcon")
    prefix = sys.prefix
    env = dict(os.environ, AMENT_PREFIX_PATH=prefix, CMAKE_PREFIX_PATH=prefix)
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    result = subprocess.run(
        [
            *(str(Path(sys.executable).parent / "colcon"), "build"),
            *("--base-paths", str(ROOT), str(ROOT / "msg_defs")),
            *("--build-base", str(work / "build"), "--install-base", str(work / "install")),
            "--event-handlers",
            "console_direct-",
            *("--cmake-args", "-DBUILD_TESTING=OFF", f"-DPython3_EXECUTABLE={sys.executable}"),
        ],
        cwd=work,
        env=dict(env, COLCON_LOG_PATH=str(work / "log")),
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return work / "install"


def _in_install(install: Path, command: str, cwd: Path) -> subprocess.CompletedProcess[str]:
    """Run a shell command with the install space sourced, as a plant engineer would."""
    return subprocess.run(
        ["bash", "-c", f"source {install}/setup.bash && {command}"],
        cwd=cwd,
        capture_output=True,
        text=True,
        check=False,
        timeout=600,
    )


def test_colcon_installs_every_console_script_where_ros2_run_looks(install_space):
    scripts = install_space / "boiler_ctrl" / "lib" / "boiler_ctrl"
    assert "boiler-ctrl" in CONSOLE_SCRIPTS  # the metadata was found
    assert sorted(p.name for p in scripts.iterdir()) == CONSOLE_SCRIPTS
    assert (install_space / "boiler_ctrl" / "share" / "boiler_ctrl" / "config" / "signals.yaml").is_file()
    assert (install_space / "boiler_ctrl_msgs" / "share" / "boiler_ctrl_msgs" / "msg" / "PlantFrame.msg").is_file()
    assert (install_space / "boiler_ctrl" / "share" / "boiler_ctrl" / "config" / "foxglove_layout.json").is_file()


def test_colcon_installs_the_launch_file_and_it_describes_the_graph(install_space, model_file, monkeypatch):
    """The launch package has no PyPI wheel, so the installed file is imported against stand-ins
    for launch and launch_ros (``test/nodes/launch_standins.py``; ``test/nodes/test_launch_file.py``
    starts what it describes) and evaluated with the installed share directory."""
    from test.nodes import launch_standins as ls

    share = install_space / "boiler_ctrl" / "share" / "boiler_ctrl"
    launch_file = share / "launch" / "boiler_ctrl.launch.py"
    assert launch_file.read_text() == (ROOT / "launch" / "boiler_ctrl.launch.py").read_text()
    module = ls.load_launch_file(launch_file, monkeypatch)
    launched = ls.describe(module, {"namespace": "unit2", "model": str(model_file)}, {"boiler_ctrl": share})
    assert set(launched.declared) == {
        "namespace",
        "params_file",
        "model",
        "source",
        "record_dir",
        "sim_time",
        "autostart",
    }
    assert set(launched.nodes) == {"predictor", "optimizer", "setpoint", "dcs_bridge"}  # no record_dir: no recorder
    for node in launched.nodes.values():
        params_file = ls.perform(node.kwargs["parameters"][0], launched.context)
        assert params_file == str(share / "config" / "graph.params.yaml")
        assert ls.perform(node.kwargs["executable"], launched.context) in CONSOLE_SCRIPTS


def test_the_install_space_replays_a_bag_and_audits_its_recording(install_space, model_file, tmp_path):
    where = _in_install(
        install_space,
        f"{sys.executable} -c 'import boiler_ctrl, boiler_ctrl_msgs, boiler_ctrl.core.paths as p; "
        "print(boiler_ctrl.__file__); print(boiler_ctrl_msgs.__file__); print(p.config_dir())'",
        tmp_path,  # outside the checkout, so nothing resolves to the source tree by accident
    )
    assert where.returncode == 0, where.stderr
    for line in where.stdout.split():
        assert line.startswith(str(install_space)), where.stdout
    cli = install_space / "boiler_ctrl" / "lib" / "boiler_ctrl" / "boiler-ctrl"
    run = _in_install(
        install_space,
        f"{cli} run --source bag --bag {ROOT / 'bags' / 'twin_3d'} --models {model_file} "
        f"--record {tmp_path / 'rec'} --mode ON",
        tmp_path,
    )
    assert run.returncode == 0, run.stdout[-2000:] + run.stderr[-2000:]
    audit = _in_install(install_space, f"{cli} audit {tmp_path / 'rec'}", tmp_path)
    assert audit.returncode == 0 and "VERIFIED" in audit.stdout, audit.stdout + audit.stderr
