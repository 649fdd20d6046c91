"""Progress bars for anything that takes more than a couple of seconds (on stderr, TTY only)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

from tqdm import tqdm


@contextmanager
def progress_bar(total: int, label: str) -> Iterator[Callable[[int], None]]:
    """Yield an ``advance(n)`` callable; the bar hides itself when stderr is not a terminal."""
    with tqdm(total=total, desc=label, unit="tick", disable=None, leave=False, dynamic_ncols=True) as bar:
        yield bar.update
