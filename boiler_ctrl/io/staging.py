"""Writing output files so that nothing half-written ever looks complete."""

from __future__ import annotations

import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from boiler_ctrl.core.errors import RecordingError


@contextmanager
def complete_or_nothing(out: Path) -> Iterator[Path]:
    """Yield a path of the same name inside a hidden staging folder beside ``out``; move it to
    ``out`` only if the block finishes.

    So an interrupted or failed write never leaves something at ``out`` that looks complete, and
    what is written inside (a bag names its MCAP file after its folder) already has its final name.
    Raises RecordingError if ``out`` exists or its folder is not writable.
    """
    out = Path(out)
    if out.exists():
        raise RecordingError(f"{out}: exists already; choose a new output path")
    staging = out.with_name(f".{out.name}.partial")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir()
    except OSError as err:
        raise RecordingError(f"{out.parent}: cannot write here: {err.strerror or err}") from err
    try:
        yield staging / out.name
        (staging / out.name).rename(out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
