"""The plant's signal catalog: the one source of truth for signal names, units, roles and limits.

A catalog is loaded once (:func:`load_catalog`), validated, and passed down as an immutable
:class:`Catalog`. Nothing else in the project writes a signal name or a count.
"""

from __future__ import annotations

import enum
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.core.documents import finite_number, load_yaml
from boiler_ctrl.core.errors import CatalogError
from boiler_ctrl.core.hashing import sha256_json
from boiler_ctrl.core.names import name_list
from boiler_ctrl.core.paths import config_dir

CATALOG_SCHEMA = "boiler_ctrl.catalog/1"
MAX_TICK_S = 86_400.0
DEFAULT_CATALOG_PATH = config_dir() / "signals.yaml"


class Role(enum.Enum):
    """What the controller does with a signal."""

    TARGET = "target"  # predicted and optimised (zone temperatures, flue O2)
    CONTROLLABLE = "controllable"  # chosen by the optimizer (feed rates, throttle openings)
    MEASURED = "measured"  # observed only (load, NOx, steam conditions, ...)


@dataclass(frozen=True)
class Signal:
    """One catalog entry. Limits are in the signal's engineering unit.

    ``valid_min``/``valid_max`` bound what is physically possible: anything outside is bad data.
    Controllables also carry operating bounds and the largest move allowed per tick.
    ``kind`` is a free tag (``zone_temperature``, ``coal_feed``, ...) the digital twin uses to know
    what physics a signal stands for; the controller itself never reads it.
    """

    name: str
    unit: str
    role: Role
    valid_min: float
    valid_max: float
    kind: str = ""
    description: str = ""
    lower: float | None = None
    upper: float | None = None
    max_move_per_tick: float | None = None


@dataclass(frozen=True)
class Group:
    """A named set of signals of one role, referred to by sum constraints and objective terms."""

    name: str
    role: Role
    members: tuple[str, ...]


@dataclass(frozen=True)
class Catalog:
    """The validated catalog. Build it with :func:`load_catalog` or :func:`catalog_from_document`."""

    plant: str
    tick_s: float
    signals: tuple[Signal, ...]
    groups: Mapping[str, Group]
    source: str = field(default="<memory>", compare=False)
    document: Mapping[str, Any] = field(default_factory=dict, compare=False, repr=False)

    @cached_property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.signals)

    @cached_property
    def index(self) -> Mapping[str, int]:
        """Column of each signal name in a frame ordered as the catalog."""
        return {n: i for i, n in enumerate(self.names)}

    def by_role(self, role: Role) -> tuple[Signal, ...]:
        return tuple(s for s in self.signals if s.role is role)

    @cached_property
    def targets(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.by_role(Role.TARGET))

    @cached_property
    def controllables(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.by_role(Role.CONTROLLABLE))

    @cached_property
    def measured(self) -> tuple[str, ...]:
        return tuple(s.name for s in self.by_role(Role.MEASURED))

    def columns(self, names: Sequence[str]) -> np.ndarray:
        """Integer column indices of ``names`` in a catalog-ordered frame."""
        try:
            return np.array([self.index[n] for n in names], dtype=np.intp)
        except KeyError as err:
            raise CatalogError(f"{self.source}: no signal named {err.args[0]!r}") from err

    def signal(self, name: str) -> Signal:
        try:
            return self.signals[self.index[name]]
        except KeyError as err:
            raise CatalogError(f"{self.source}: no signal named {name!r}") from err

    @cached_property
    def valid_min(self) -> np.ndarray:
        return _frozen(np.array([s.valid_min for s in self.signals]))

    @cached_property
    def valid_max(self) -> np.ndarray:
        return _frozen(np.array([s.valid_max for s in self.signals]))

    @cached_property
    def controllable_lower(self) -> np.ndarray:
        return _frozen(np.array([s.lower for s in self.by_role(Role.CONTROLLABLE)], dtype=float))

    @cached_property
    def controllable_upper(self) -> np.ndarray:
        return _frozen(np.array([s.upper for s in self.by_role(Role.CONTROLLABLE)], dtype=float))

    @cached_property
    def max_move_per_tick(self) -> np.ndarray:
        return _frozen(np.array([s.max_move_per_tick for s in self.by_role(Role.CONTROLLABLE)], dtype=float))

    def group(self, name: str) -> Group:
        try:
            return self.groups[name]
        except KeyError as err:
            raise CatalogError(f"{self.source}: no group named {name!r}; groups are {sorted(self.groups)}") from err

    def of_kind(self, kind: str) -> tuple[str, ...]:
        return tuple(s.name for s in self.signals if s.kind == kind)

    @cached_property
    def sha256(self) -> str:
        return sha256_json(self.document)


def _frozen(array: np.ndarray) -> np.ndarray:
    array.setflags(write=False)
    return array


def load_catalog(path: str | Path | None = None) -> Catalog:
    """Load and validate a catalog YAML file (default: ``config/signals.yaml``).

    Raises:
        CatalogError: the file cannot be read or parsed, or any entry is invalid; the message
            names the file, the entry and the problem.
    """
    path = Path(path) if path is not None else DEFAULT_CATALOG_PATH
    document = load_yaml(path, "signal catalog", CatalogError)
    return catalog_from_document(document, source=str(path))


def catalog_from_document(document: Any, source: str = "<memory>") -> Catalog:
    """Validate a parsed catalog document. Raises :class:`CatalogError` naming the problem."""
    if not isinstance(document, dict):
        raise CatalogError(f"{source}: a catalog is a mapping with 'schema', 'signals' and 'groups'")
    if document.get("schema") != CATALOG_SCHEMA:
        raise CatalogError(f"{source}: 'schema' must be {CATALOG_SCHEMA!r}, found {document.get('schema')!r}")
    unknown = set(document) - {"schema", "plant", "tick_s", "signals", "groups"}
    if unknown:
        raise CatalogError(f"{source}: unknown top-level keys {sorted(unknown)}")
    tick_s = finite_number(document.get("tick_s", 432.0), f"{source}: 'tick_s'", CatalogError)
    if not 0 < tick_s <= MAX_TICK_S:
        raise CatalogError(f"{source}: 'tick_s' must lie in (0, {MAX_TICK_S:g}] seconds, found {tick_s}")
    raw_signals = document.get("signals")
    if not isinstance(raw_signals, list) or not raw_signals:
        raise CatalogError(f"{source}: 'signals' must be a non-empty list")

    signals: list[Signal] = []
    seen: dict[str, int] = {}
    for i, entry in enumerate(raw_signals):
        signal = _parse_signal(entry, f"{source}: signals[{i}]")
        if signal.name in seen:
            raise CatalogError(
                f"{source}: signals[{i}] {signal.name!r}: duplicate name (first at signals[{seen[signal.name]}])"
            )
        seen[signal.name] = i
        signals.append(signal)

    by_name = {s.name: s for s in signals}
    groups = _parse_groups(document.get("groups", {}), by_name, source)
    for role in (Role.TARGET, Role.CONTROLLABLE):
        if not any(s.role is role for s in signals):
            raise CatalogError(f"{source}: the catalog has no signal with role {role.value!r}")
    return Catalog(
        plant=str(document.get("plant", "unnamed")),
        tick_s=tick_s,
        signals=tuple(signals),
        groups=groups,
        source=source,
        document=document,
    )


_SIGNAL_KEYS = {"name", "unit", "role", "valid", "kind", "description", "bounds", "max_move_per_tick"}


def _parse_signal(entry: Any, where: str) -> Signal:
    if not isinstance(entry, dict):
        raise CatalogError(f"{where}: each signal is a mapping, found {type(entry).__name__}")
    name = entry.get("name")
    if not isinstance(name, str) or not name.isidentifier():
        raise CatalogError(f"{where}: 'name' must be an identifier-like string, found {name!r}")
    where = f"{where} {name!r}"
    unknown = set(entry) - _SIGNAL_KEYS
    if unknown:
        raise CatalogError(f"{where}: unknown keys {sorted(unknown)}")
    try:
        role = Role(entry.get("role"))
    except ValueError as err:
        choices = ", ".join(r.value for r in Role)
        raise CatalogError(f"{where}: unknown role {entry.get('role')!r} (one of {choices})") from err
    unit = entry.get("unit")
    if not isinstance(unit, str) or not unit:
        raise CatalogError(f"{where}: 'unit' must be a non-empty string")
    valid_min, valid_max = _range(entry.get("valid"), f"{where}: 'valid'")
    lower = upper = move = None
    if role is Role.CONTROLLABLE:
        if "bounds" not in entry or "max_move_per_tick" not in entry:
            raise CatalogError(f"{where}: a controllable needs 'bounds' and 'max_move_per_tick'")
        lower, upper = _range(entry["bounds"], f"{where}: 'bounds'")
        if lower < valid_min or upper > valid_max:
            raise CatalogError(
                f"{where}: bounds [{lower}, {upper}] lie outside the valid range [{valid_min}, {valid_max}]"
            )
        move = finite_number(entry["max_move_per_tick"], f"{where}: 'max_move_per_tick'", CatalogError)
        if move <= 0:
            raise CatalogError(f"{where}: 'max_move_per_tick' must be positive, found {move}")
    elif "bounds" in entry or "max_move_per_tick" in entry:
        raise CatalogError(f"{where}: only controllables take 'bounds' and 'max_move_per_tick'")
    return Signal(
        name=name,
        unit=unit,
        role=role,
        valid_min=valid_min,
        valid_max=valid_max,
        kind=str(entry.get("kind", "")),
        description=str(entry.get("description", "")),
        lower=lower,
        upper=upper,
        max_move_per_tick=move,
    )


def _parse_groups(raw: Any, by_name: Mapping[str, Signal], source: str) -> dict[str, Group]:
    if not isinstance(raw, dict):
        raise CatalogError(f"{source}: 'groups' must map group names to lists of signal names")
    groups: dict[str, Group] = {}
    for group_name, members in raw.items():
        where = f"{source}: groups.{group_name}"
        if not isinstance(members, list) or not members or not all(isinstance(m, str) for m in members):
            raise CatalogError(f"{where}: must be a non-empty list of signal names")
        if len(set(members)) != len(members):
            raise CatalogError(f"{where}: names a signal twice")
        missing = [m for m in members if m not in by_name]
        if missing:
            raise CatalogError(f"{where}: names signals that are not in the catalog: {name_list(missing)}")
        roles = {by_name[m].role for m in members}
        if len(roles) != 1:
            raise CatalogError(f"{where}: mixes roles {sorted(r.value for r in roles)}; a group has one role")
        groups[str(group_name)] = Group(name=str(group_name), role=roles.pop(), members=tuple(members))
    return groups


def _range(value: Any, where: str) -> tuple[float, float]:
    if not isinstance(value, list) or len(value) != 2:
        raise CatalogError(f"{where} must be a list [lower, upper], found {value!r}")
    lower, upper = (
        finite_number(value[0], f"{where} lower", CatalogError),
        finite_number(value[1], f"{where} upper", CatalogError),
    )
    if lower >= upper:
        raise CatalogError(f"{where}: lower bound {lower} is not below upper bound {upper}")
    return lower, upper
