"""Plant history: a time-ordered table of catalog-ordered samples, the core's unit of plant data.

Plant time is integer nanoseconds since the Unix epoch (UTC) everywhere; ISO 8601 is for people.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from datetime import UTC, datetime, tzinfo

import numpy as np

from boiler_ctrl.core.errors import DataError

NS_PER_S = 1_000_000_000


def iso_from_ns(stamp_ns: int) -> str:
    """``2026-01-01T00:07:12Z`` (microseconds shown when not zero)."""
    seconds, nanos = divmod(int(stamp_ns), NS_PER_S)
    base = datetime.fromtimestamp(seconds, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{base}.{nanos // 1000:06d}Z" if nanos else f"{base}Z"


def ns_from_iso(text: str, zone: tzinfo = UTC) -> int:
    """Parse ISO 8601 (``Z`` or an offset; without one, in ``zone``) to integer ns. Raises ValueError."""
    parsed = datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    if parsed.tzinfo is None:
        parsed = parsed.replace(tzinfo=zone)
    whole = int(parsed.replace(microsecond=0).timestamp())
    return whole * NS_PER_S + parsed.microsecond * 1000


DUPLICATE_STAMP = "a timestamp repeated (the first row kept)"


def first_of_each_stamp(stamps_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(order, starts)``: the rows in time order (stable: rows of one stamp stay in their given
    order) and where each stamp's rows start in it. ``order[starts]`` are the rows a history keeps,
    the first of each stamp, in time order; ``starts`` also delimits each stamp's repeats."""
    order = np.argsort(stamps_ns, kind="stable")
    in_time = stamps_ns[order]
    starts = np.flatnonzero(np.concatenate([[True], in_time[1:] > in_time[:-1]])) if in_time.size else order[:0]
    return order, starts


@dataclass(frozen=True)
class Provenance:
    """How a history was read: where from, how many rows the source held, and how many were left
    out while reading, by reason."""

    source: str
    read: int
    dropped: Mapping[str, int]


@dataclass(frozen=True)
class PlantHistory:
    """``values[i, j]`` is signal ``names[j]`` at plant time ``stamps_ns[i]`` (int64 ns since the epoch).

    Rows are strictly increasing in time. Missing samples are absent rows, never NaN-filled rows, so
    a gap shows as a stamp step larger than the tick.
    """

    names: tuple[str, ...]
    stamps_ns: np.ndarray  # (n,) int64
    values: np.ndarray  # (n, m) float64
    provenance: Provenance | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        if self.stamps_ns.ndim != 1 or self.values.ndim != 2:
            raise DataError("history: stamps must be 1-D and values 2-D")
        if self.values.shape != (self.stamps_ns.shape[0], len(self.names)):
            raise DataError(
                f"history: values have shape {self.values.shape}, expected ({self.stamps_ns.shape[0]}, {len(self.names)})"
            )
        if self.stamps_ns.size > 1 and not np.all(np.diff(self.stamps_ns) > 0):
            raise DataError("history: stamps must be strictly increasing")

    @classmethod
    def from_unsorted(
        cls,
        names: tuple[str, ...],
        stamps_ns: np.ndarray,
        values: np.ndarray,
        source: str = "",
        dropped: Mapping[str, int] | None = None,
    ) -> PlantHistory:
        """Sort rows by stamp; of rows with the same stamp keep the first (historians repeat rows).
        ``dropped``: rows the reader already left out (they count as read)."""
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        order, starts = first_of_each_stamp(stamps_ns)
        kept = order[starts]
        left_out = dict(dropped or {})
        if stamps_ns.size > kept.size:
            left_out[DUPLICATE_STAMP] = int(stamps_ns.size - kept.size)
        provenance = Provenance(source, int(stamps_ns.size) + sum((dropped or {}).values()), left_out)
        return cls(names, stamps_ns[kept], np.asarray(values, dtype=np.float64)[kept], provenance)

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    def column(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self.names.index(name)]
        except ValueError as err:
            raise DataError(f"history: no column {name!r}") from err

    def select(self, rows: slice | np.ndarray) -> PlantHistory:
        return PlantHistory(self.names, self.stamps_ns[rows], self.values[rows])

    def interval_s(self) -> float:
        """The data's sampling interval: the median step between rows (NaN with fewer than 2 rows)."""
        steps = np.diff(self.stamps_ns)
        return float(np.median(steps)) / NS_PER_S if steps.size else math.nan

    def segment_ids(self, tick_s: float, tolerance: float = 0.5) -> np.ndarray:
        """Integer id per row that changes wherever consecutive stamps are not one tick apart.

        A step of more than ``(1 + tolerance) * tick_s`` is a gap (missing samples or a restart);
        lag windows must not cross it.
        """
        if len(self) == 0:
            return np.zeros(0, dtype=np.int64)
        gap = np.diff(self.stamps_ns) > (1.0 + tolerance) * tick_s * NS_PER_S
        return np.concatenate([[0], np.cumsum(gap)]).astype(np.int64)
