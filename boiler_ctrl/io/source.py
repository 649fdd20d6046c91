"""Load plant history from whichever source the user named (bag directory or historian CSV)."""

from __future__ import annotations

from pathlib import Path

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import DataError
from boiler_ctrl.core.history import PlantHistory
from boiler_ctrl.io.historian_csv import DEFAULT_FORMAT, CsvFormat


def load_history(
    catalog: Catalog,
    bag: str | Path | None = None,
    csv: str | Path | None = None,
    csv_format: CsvFormat = DEFAULT_FORMAT,
) -> PlantHistory:
    """Exactly one of ``bag`` and ``csv`` (written as ``csv_format`` says, and the rows it selects).
    Raises DataError naming the source and the problem."""
    if (bag is None) == (csv is None):
        raise DataError("give exactly one of --bag DIR and --csv FILE")
    if bag is not None and csv_format.selects_rows:
        raise DataError(
            f"{bag}: --since, --until and --max-rows choose rows of a historian export (--csv) as it is read; "
            "a bag is read whole"
        )
    if bag is not None:
        from boiler_ctrl.io.bag import read_history_bag

        if not Path(bag).is_dir():
            raise DataError(f"{bag}: not a bag directory")
        return read_history_bag(Path(bag), catalog)
    from boiler_ctrl.io.historian_csv import read_history_csv

    return read_history_csv(Path(str(csv)), catalog, csv_format)
