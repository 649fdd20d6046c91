"""Controller configuration (``config/controller.yaml``): loaded once, validated against the catalog,
immutable. Infeasible settings are refused at start-up with the reason in words.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.errors import ConfigError
from boiler_ctrl.core.hashing import sha256_json
from boiler_ctrl.core.paths import config_dir

CONFIG_SCHEMA = "boiler_ctrl.controller/1"
DEFAULT_CONFIG_PATH = config_dir() / "controller.yaml"


class Direction(enum.Enum):
    MAXIMIZE = "maximize"
    MINIMIZE = "minimize"


@dataclass(frozen=True)
class BalanceTerm:
    targets: tuple[int, ...]  # indices into catalog.targets
    weight: float
    scale: float
    group: str


@dataclass(frozen=True)
class LevelTerm:
    targets: tuple[int, ...]
    direction: Direction
    weight: float
    scale: float
    group: str


@dataclass(frozen=True)
class SumConstraint:
    """Sum of ``members`` (indices into catalog.controllables): equal to a signal, or in a band."""

    group: str
    members: tuple[int, ...]
    equals_signal: str | None = None
    band_fraction: float | None = None


@dataclass(frozen=True)
class OutputLimit:
    target: int  # index into catalog.targets
    lower: float  # -inf when absent
    upper: float  # +inf when absent


@dataclass(frozen=True)
class SolverSettings:
    """OSQP settings (see config/controller.yaml). ``eps_abs``/``eps_rel`` are the first pass;
    a result whose optimality certificate exceeds ``optimality_tol`` (objective units) is refined
    to ``refine_eps`` from where it stopped. ``time_limit_s`` applies to each pass."""

    max_iter: int = 4000
    time_limit_s: float = 0.05
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    refine_eps: float = 1e-6
    optimality_tol: float = 1e-6
    check_dualgap: bool = False
    rho: float = 0.1
    check_termination: int = 5


@dataclass(frozen=True)
class InputPolicy:
    """How bad input is handled (see boiler_ctrl.core.validation)."""

    critical: tuple[int, ...]  # catalog indices of signals whose bad reads shed to HOLD
    max_bad_reads: int = 2
    resume_after_good_ticks: int = 3
    stuck_ticks: int = 20
    max_age_s: float = 1296.0
    noncritical_hold: bool = True  # False: a bad non-critical signal drops the tick


@dataclass(frozen=True)
class ControllerConfig:
    compensation_window: int
    balance: tuple[BalanceTerm, ...]
    level: tuple[LevelTerm, ...]
    move_suppression: float
    sums: tuple[SumConstraint, ...]
    outputs: tuple[OutputLimit, ...]
    max_move_per_tick: np.ndarray  # (controllables,), catalog values with overrides
    solver: SolverSettings
    inputs: InputPolicy
    document: dict[str, Any]
    source: str

    @property
    def sha256(self) -> str:
        return sha256_json(self.document)


def load_config(catalog: Catalog, path: str | Path | None = None) -> ControllerConfig:
    """Load ``config/controller.yaml`` (or ``path``). Raises ConfigError naming file, key and problem."""
    path = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as err:
        raise ConfigError(f"{path}: cannot read configuration: {err.strerror or err}") from err
    except yaml.YAMLError as err:
        raise ConfigError(f"{path}: not valid YAML: {err}") from err
    return config_from_document(document, catalog, str(path))


def config_from_document(document: Any, catalog: Catalog, source: str = "<memory>") -> ControllerConfig:
    if not isinstance(document, dict) or document.get("schema") != CONFIG_SCHEMA:
        raise ConfigError(f"{source}: 'schema' must be {CONFIG_SCHEMA!r}")
    targets = list(catalog.targets)
    controllables = list(catalog.controllables)

    def group_indices(where: str, name: Any, role: Role) -> tuple[int, ...]:
        if name not in catalog.groups:
            raise ConfigError(
                f"{source}: {where}: unknown group {name!r} (catalog {catalog.source} has {sorted(catalog.groups)})"
            )
        group = catalog.groups[name]
        if group.role is not role:
            raise ConfigError(f"{source}: {where}: group {name!r} holds {group.role.value}s, expected {role.value}s")
        pool = targets if role is Role.TARGET else controllables
        return tuple(pool.index(m) for m in group.members)

    def positive(where: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value <= 0:
            raise ConfigError(f"{source}: {where} must be a positive number, found {value!r}")
        return float(value)

    def non_negative(where: str, value: Any) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value) or value < 0:
            raise ConfigError(f"{source}: {where} must be a non-negative number, found {value!r}")
        return float(value)

    window = document.get("compensation_window", 50)
    if isinstance(window, bool) or not isinstance(window, int) or window < 1:
        raise ConfigError(f"{source}: compensation_window must be an integer >= 1, found {window!r}")

    objective = document.get("objective") or {}
    balance = tuple(
        BalanceTerm(
            group_indices(f"objective.balance[{i}]", t.get("group"), Role.TARGET),
            non_negative(f"objective.balance[{i}].weight", t.get("weight")),
            positive(f"objective.balance[{i}].scale_per_unit", t.get("scale_per_unit")),
            str(t.get("group")),
        )
        for i, t in enumerate(objective.get("balance") or [])
    )
    level = []
    for i, t in enumerate(objective.get("level") or []):
        try:
            direction = Direction(t.get("direction"))
        except ValueError as err:
            raise ConfigError(f"{source}: objective.level[{i}].direction must be 'maximize' or 'minimize'") from err
        level.append(
            LevelTerm(
                group_indices(f"objective.level[{i}]", t.get("group"), Role.TARGET),
                direction,
                non_negative(f"objective.level[{i}].weight", t.get("weight")),
                positive(f"objective.level[{i}].scale_per_unit", t.get("scale_per_unit")),
                str(t.get("group")),
            )
        )
    move_suppression = non_negative("objective.move_suppression", objective.get("move_suppression", 0.0))

    constraints = document.get("constraints") or {}
    moves = np.array(catalog.max_move_per_tick, dtype=float)
    for name, value in (constraints.get("move_limits") or {}).items():
        if name not in controllables:
            raise ConfigError(f"{source}: constraints.move_limits: {name!r} is not a controllable")
        moves[controllables.index(name)] = non_negative(f"constraints.move_limits.{name}", value)
    moves.setflags(write=False)

    sums: list[SumConstraint] = []
    for i, s in enumerate(constraints.get("sums") or []):
        where = f"constraints.sums[{i}]"
        members = group_indices(where, s.get("group"), Role.CONTROLLABLE)
        if any(existing.group == s["group"] for existing in sums):
            raise ConfigError(
                f"{source}: {where}: group {s['group']!r} already has a sum constraint; give each group once"
            )
        equals, band = s.get("equals_signal"), s.get("band_fraction_of_current")
        if (equals is None) == (band is None):
            raise ConfigError(f"{source}: {where}: give exactly one of 'equals_signal' and 'band_fraction_of_current'")
        if equals is not None and equals not in catalog.index:
            raise ConfigError(f"{source}: {where}: equals_signal {equals!r} is not a catalog signal")
        sums.append(
            SumConstraint(
                str(s["group"]),
                members,
                equals_signal=equals,
                band_fraction=None if band is None else non_negative(f"{where}.band_fraction_of_current", band),
            )
        )

    outputs: list[OutputLimit] = []
    for i, o in enumerate(constraints.get("outputs") or []):
        where = f"constraints.outputs[{i}]"
        if "group" in o:
            indices = group_indices(where, o["group"], Role.TARGET)
        elif o.get("signal") in targets:
            indices = (targets.index(o["signal"]),)
        else:
            raise ConfigError(f"{source}: {where}: needs a target 'group' or 'signal', found {o!r}")
        lower, upper = float(o.get("min", -math.inf)), float(o.get("max", math.inf))
        if lower >= upper:
            raise ConfigError(f"{source}: {where}: min {lower} is not below max {upper}")
        outputs.extend(OutputLimit(k, lower, upper) for k in indices)

    solver_doc = document.get("solver") or {}
    if not isinstance(solver_doc, dict):
        raise ConfigError(f"{source}: 'solver' must be a mapping")
    defaults = SolverSettings()
    unknown = set(solver_doc) - set(SolverSettings.__dataclass_fields__)
    if unknown:
        raise ConfigError(f"{source}: solver: unknown keys {sorted(unknown)}")

    def setting(key: str) -> float:
        return positive(f"solver.{key}", solver_doc.get(key, getattr(defaults, key)))

    check_dualgap = solver_doc.get("check_dualgap", defaults.check_dualgap)
    if not isinstance(check_dualgap, bool):
        raise ConfigError(f"{source}: solver.check_dualgap must be true or false, found {check_dualgap!r}")
    solver = SolverSettings(
        max_iter=int(setting("max_iter")),
        time_limit_s=setting("time_limit_s"),
        eps_abs=setting("eps_abs"),
        eps_rel=setting("eps_rel"),
        refine_eps=setting("refine_eps"),
        optimality_tol=setting("optimality_tol"),
        check_dualgap=check_dualgap,
        rho=setting("rho"),
        check_termination=int(setting("check_termination")),
    )
    inputs = _input_policy(document.get("inputs") or {}, catalog, sums, source)
    config = ControllerConfig(
        compensation_window=window,
        balance=balance,
        level=tuple(level),
        move_suppression=move_suppression,
        sums=tuple(sums),
        outputs=tuple(outputs),
        max_move_per_tick=moves,
        solver=solver,
        inputs=inputs,
        document=document,
        source=source,
    )
    check_feasible(config, catalog)
    return config


def _input_policy(doc: Any, catalog: Catalog, sums: list[SumConstraint], source: str) -> InputPolicy:
    if not isinstance(doc, dict):
        raise ConfigError(f"{source}: 'inputs' must be a mapping")
    unknown = set(doc) - {
        "critical",
        "max_bad_reads",
        "resume_after_good_ticks",
        "stuck_ticks",
        "max_age_s",
        "noncritical_bad",
    }
    if unknown:
        raise ConfigError(f"{source}: inputs: unknown keys {sorted(unknown)}")
    if "critical" in doc:
        critical: set[int] = set()
        for entry in doc["critical"] or []:
            if entry in catalog.groups:
                critical.update(catalog.index[m] for m in catalog.groups[entry].members)
            elif entry in catalog.index:
                critical.add(catalog.index[entry])
            else:
                raise ConfigError(
                    f"{source}: inputs.critical: {entry!r} is neither a group nor a signal of catalog {catalog.source}"
                )
    else:  # what the controller cannot do without: targets, controllables, the signals sums follow
        critical = {catalog.index[n] for n in (*catalog.targets, *catalog.controllables)}
        critical.update(catalog.index[s.equals_signal] for s in sums if s.equals_signal)

    def count(key: str, default: int) -> int:
        value = doc.get(key, default)
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ConfigError(f"{source}: inputs.{key} must be an integer >= 1, found {value!r}")
        return value

    hold = doc.get("noncritical_bad", "hold")
    if hold not in ("hold", "drop"):
        raise ConfigError(f"{source}: inputs.noncritical_bad must be 'hold' or 'drop', found {hold!r}")
    max_age = doc.get("max_age_s", 3 * catalog.tick_s)
    if isinstance(max_age, bool) or not isinstance(max_age, (int, float)) or max_age <= 0:
        raise ConfigError(f"{source}: inputs.max_age_s must be a positive number, found {max_age!r}")
    return InputPolicy(
        critical=tuple(sorted(critical)),
        max_bad_reads=count("max_bad_reads", 2),
        resume_after_good_ticks=count("resume_after_good_ticks", 3),
        stuck_ticks=count("stuck_ticks", 20),
        max_age_s=float(max_age),
        noncritical_hold=hold == "hold",
    )


def check_feasible(config: ControllerConfig, catalog: Catalog) -> None:
    """Refuse, in words, settings that no plant state could satisfy."""
    lower, upper = catalog.controllable_lower, catalog.controllable_upper
    for s in config.sums:
        members = list(s.members)
        lo, hi = float(lower[members].sum()), float(upper[members].sum())
        if s.equals_signal is not None:
            signal = catalog.signal(s.equals_signal)
            if signal.valid_max < lo or signal.valid_min > hi:
                raise ConfigError(
                    f"{config.source}: sum of group {s.group!r} must equal {s.equals_signal}, whose valid range "
                    f"[{signal.valid_min:g}, {signal.valid_max:g}] never meets what the bounds allow [{lo:g}, {hi:g}]"
                )
            if not np.any(config.max_move_per_tick[members] > 0):
                raise ConfigError(
                    f"{config.source}: every member of group {s.group!r} has a move limit of 0, so its sum can never "
                    f"follow {s.equals_signal} when it changes"
                )
