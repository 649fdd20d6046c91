"""A recorder that cannot record (issue #24, item 1): the controller holds, says why and keeps
trying; when writing works again the recording goes on in the next file, after a gap the audit
sees. No traceback, no exit, never an empty file, and no command goes out unrecorded (the tick in
flight when a write fails goes into the next file).

The disk fills two ways: a recorder whose writes fail with ENOSPC past a budget (in this process;
runs anywhere), and a real 2 MB tmpfs filling up, with the run in its own process and with one
process per node (needs the right to mount, as root in a container; skipped elsewhere).
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from boiler_ctrl.audit import audit_run
from boiler_ctrl.core import topics
from boiler_ctrl.io.mcap_scan import scan_mcap
from boiler_ctrl.io.recording import recording_files

CLI = [sys.executable, "-m", "boiler_ctrl.commands.cli"]


class Console:
    """A run's stderr, read line by line as it comes; ``on_line`` sees each line."""

    def __init__(self, proc: subprocess.Popen[str], on_line: Callable[[str], None]) -> None:
        self.lines: list[str] = []
        self.proc, self.on_line = proc, on_line
        self.thread = threading.Thread(target=self._read, daemon=True)
        self.thread.start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)
            self.on_line(line)

    def wait(self, timeout: float) -> tuple[int, str, str]:
        """(exit status, stdout, stderr); stderr is the reader thread's alone (communicate() would
        race it for the pipe). A run still going after ``timeout`` is stopped (and fails)."""
        assert self.proc.stdout is not None
        try:
            code = self.proc.wait(timeout=timeout)
        finally:
            if self.proc.poll() is None:
                self.proc.kill()
                self.proc.wait()
        self.thread.join(timeout=10)
        return code, self.proc.stdout.read(), "".join(self.lines)


def run_cli(args: list[str], on_line: Callable[[str], None], **popen: object) -> Console:
    proc = subprocess.Popen(
        [*CLI, *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        **popen,  # type: ignore[call-overload]
    )
    return Console(proc, on_line)


def commanded(out: str) -> int:
    match = re.search(r"(\d+) ticks served \((\d+) commanded\)", out)
    assert match, out
    return int(match.group(2))


def recorded_commands(run_dir: Path) -> int:
    return sum(
        1
        for path in recording_files(run_dir)
        for m in scan_mcap(path).messages
        if topics.relative(m.topic) == topics.SETPOINT
    )


def assert_recorded_after_a_gap(run_dir: Path, commands: int) -> None:
    files = recording_files(run_dir)
    assert len(files) >= 2, files  # the recording went on in the next file
    assert all(p.stat().st_size > 0 for p in run_dir.iterdir()), [(p.name, p.stat().st_size) for p in run_dir.iterdir()]
    # every command that went out is recorded (the one in flight at a failure in the next file)
    assert recorded_commands(run_dir) == commands, (recorded_commands(run_dir), commands)
    report = audit_run(run_dir)
    assert report.verdict == "VERIFIED_WITH_GAPS", report.failures[:5]


class FullDisk:
    """``os`` for the recorder's module, with a disk of ``budget`` bytes under ``run_dir``: a write
    past it fails with ENOSPC (nothing of it written), until ``failures_until_free`` writes have
    failed; then there is space again. Everything else is the real ``os``."""

    def __init__(self, run_dir: Path, budget: int, failures_until_free: int) -> None:
        self.run_dir, self.budget, self.left = run_dir, budget, failures_until_free
        self.failures = 0

    def write(self, fd: int, data: bytes) -> int:
        used = sum(p.stat().st_size for p in self.run_dir.iterdir()) if self.run_dir.is_dir() else 0
        if self.failures < self.left and used + len(data) > self.budget:
            self.failures += 1
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return os.write(fd, data)

    def __getattr__(self, name: str) -> object:
        return getattr(os, name)


def test_a_disk_full_holds_says_why_and_the_recording_resumes(model_file, tmp_path, monkeypatch, capfd):
    from boiler_ctrl.io import recording
    from boiler_ctrl.nodes.launcher import RunOptions, run_in_process

    run_dir = tmp_path / "run"
    disk = FullDisk(run_dir, budget=model_file.stat().st_size * 2 + 150_000, failures_until_free=15)
    monkeypatch.setattr(recording, "os", disk)
    report = run_in_process(RunOptions(source="sim", models=model_file, days=1.0, mode="ON", record=run_dir))
    err = capfd.readouterr().err
    assert disk.failures == 15, disk.failures  # it filled, was tried again every tick, and had space again
    assert "Traceback" not in err and "FATAL" not in err, err[-3000:]
    assert f"recording failed: no space left on device in {run_dir}" in err, err[-3000:]
    assert re.search(r"mode HOLD: .*recording failed: no space left on device", err), err[-3000:]
    assert "recording resumed" in err and report.ticks == 200, err[-3000:]
    assert_recorded_after_a_gap(run_dir, report.commands)


@contextlib.contextmanager
def small_filesystem(where: Path, size: str = "2m") -> Iterator[Path]:
    where.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)], capture_output=True, check=False
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs here ({done.stderr.decode().strip()})")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], check=False)


def fill(disk: Path, leave_bytes: int) -> Path:
    """A filler file that leaves about ``leave_bytes`` free on ``disk``."""
    free = shutil.disk_usage(disk).free
    filler = disk / "filler"
    filler.write_bytes(b"\0" * max(free - leave_bytes, 0))
    return filler


def test_the_disk_filling_up_holds_keeps_trying_and_resumes(model_file, tmp_path):
    with small_filesystem(tmp_path / "disk") as disk:
        filler = fill(disk, leave_bytes=model_file.stat().st_size * 2 + 200_000)
        run_dir = disk / "run"
        failed: list[float] = []

        def on_line(line: str) -> None:
            if "recording failed: no space left on device" in line and not failed:
                failed.append(time.monotonic())
                filler.unlink()  # the operator frees space; the recorder tries each tick until then

        # 160 ticks of about 9 kB: more than the space left, less than that and the filler
        args = ["run", "--source", "sim", "--days", "0.8", "--mode", "ON", "--models", str(model_file)]
        code, out, err = run_cli([*args, "--record", str(run_dir)], on_line).wait(timeout=300)
        assert code == 0, err[-3000:]
        assert "Traceback" not in err and "FATAL" not in err, err[-3000:]
        assert failed, err[-3000:]
        assert f"recording failed: no space left on device in {run_dir}" in err
        assert "recording resumed" in err, err[-3000:]
        assert_recorded_after_a_gap(run_dir, commanded(out))


def test_processes_on_a_full_disk_say_so_and_leave_no_empty_file(model_file, tmp_path):
    from boiler_ctrl.commands.cli import main as cli

    keys = tmp_path / "keys"
    assert cli(["keygen", "--commands", "--out", str(keys)]) == 0
    with small_filesystem(tmp_path / "disk") as disk:
        filler = fill(disk, leave_bytes=4096)
        run_dir = disk / "run"
        seen: dict[str, object] = {}

        def on_line(line: str) -> None:
            if "recording failed: no space left on device" in line and "at" not in seen:
                seen["at"] = time.monotonic()
                seen["files"] = [(p.name, p.stat().st_size) for p in run_dir.glob("*.mcap")] if run_dir.exists() else []
                threading.Timer(2.0, filler.unlink).start()

        args = ["run", "--processes", "--source", "sim", "--days", "0.5", "--speed", "2000", "--mode", "ON"]
        args += ["--models", str(model_file), "--command-key", str(keys / "command_key.pem")]
        code, _, err = run_cli([*args, "--record", str(run_dir)], on_line).wait(timeout=300)
        assert code == 0, err[-3000:]
        assert "at" in seen, err[-3000:]
        assert not [f for f in seen["files"] if f[1] == 0], seen["files"]  # type: ignore[union-attr]
        assert "configure failed" not in err and "refused to start" not in err, err[-3000:]
        assert "restarting" not in err, err[-3000:]  # a full disk kills no node
        assert all(p.stat().st_size > 0 for p in run_dir.iterdir())
        assert recording_files(run_dir), "nothing recorded once space came back"
        audit = audit_run(run_dir)
        assert audit.verdict != "FAILED", audit.failures[:5]
