"""Plant history: a time-ordered table of catalog-ordered samples, the core's unit of plant data.

Plant time is integer nanoseconds since the Unix epoch (UTC) everywhere; ISO 8601 is for people.
"""

from __future__ import annotations

from dataclasses import dataclass
from datetime import UTC, datetime

import numpy as np

from boiler_ctrl.core.errors import DataError

NS_PER_S = 1_000_000_000


def iso_from_ns(stamp_ns: int) -> str:
    """``2026-01-01T00:07:12Z`` (microseconds shown when not zero)."""
    seconds, nanos = divmod(int(stamp_ns), NS_PER_S)
    base = datetime.fromtimestamp(seconds, tz=UTC).strftime("%Y-%m-%dT%H:%M:%S")
    return f"{base}.{nanos // 1000:06d}Z" if nanos else f"{base}Z"


def ns_from_iso(text: str) -> int:
    """Parse ISO 8601 (``Z`` or an offset; naive means UTC) to integer ns. Raises ValueError."""
    parsed = datetime.fromisoformat(text.strip().replace("Z", "+00:00"))
    if parsed.tzinfo is None:
        parsed = parsed.replace(tzinfo=UTC)
    whole = int(parsed.replace(microsecond=0).timestamp())
    return whole * NS_PER_S + parsed.microsecond * 1000


@dataclass(frozen=True)
class PlantHistory:
    """``values[i, j]`` is signal ``names[j]`` at plant time ``stamps_ns[i]`` (int64 ns since the epoch).

    Rows are strictly increasing in time. Missing samples are absent rows, never NaN-filled rows, so
    a gap shows as a stamp step larger than the tick.
    """

    names: tuple[str, ...]
    stamps_ns: np.ndarray  # (n,) int64
    values: np.ndarray  # (n, m) float64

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
    def from_unsorted(cls, names: tuple[str, ...], stamps_ns: np.ndarray, values: np.ndarray) -> PlantHistory:
        """Sort rows by stamp; of rows with the same stamp keep the first (historians repeat rows)."""
        stamps_ns = np.asarray(stamps_ns, dtype=np.int64)
        order = np.argsort(stamps_ns, kind="stable")
        stamps_ns = stamps_ns[order]
        keep = np.concatenate([[True], np.diff(stamps_ns) > 0])
        return cls(names, stamps_ns[keep], np.asarray(values, dtype=np.float64)[order][keep])

    def __len__(self) -> int:
        return int(self.stamps_ns.shape[0])

    def column(self, name: str) -> np.ndarray:
        try:
            return self.values[:, self.names.index(name)]
        except ValueError as err:
            raise DataError(f"history: no column {name!r}") from err

    def select(self, rows: slice | np.ndarray) -> PlantHistory:
        return PlantHistory(self.names, self.stamps_ns[rows], self.values[rows])

    def segment_ids(self, tick_s: float, tolerance: float = 0.5) -> np.ndarray:
        """Integer id per row that changes wherever consecutive stamps are not one tick apart.

        A step of more than ``(1 + tolerance) * tick_s`` is a gap (missing samples or a restart);
        lag windows must not cross it.
        """
        if len(self) == 0:
            return np.zeros(0, dtype=np.int64)
        gap = np.diff(self.stamps_ns) > (1.0 + tolerance) * tick_s * NS_PER_S
        return np.concatenate([[0], np.cumsum(gap)]).astype(np.int64)
