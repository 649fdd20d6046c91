"""Lists of names in messages people read: a few names and a count, never a screenful."""

from __future__ import annotations

from collections.abc import Iterable

SHOWN = 5


def name_list(names: Iterable[str], shown: int = SHOWN) -> str:
    """``'a', 'b'`` or ``'a', 'b', 'c', 'd', 'e' and 44 more`` (empty: ``none``)."""
    names = list(names)
    if not names:
        return "none"
    head = ", ".join(repr(n) for n in names[:shown])
    return head if len(names) <= shown else f"{head} and {len(names) - shown} more"
