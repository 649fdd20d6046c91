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

from boiler_ctrl.core.catalog import Catalog, Role
from boiler_ctrl.core.compensator import MAX_WINDOW
from boiler_ctrl.core.documents import finite_number, load_yaml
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
    """A soft limit on a predicted target (``core.margins`` says how its margin is taken).

    ``margin_quantile``: the margin is that quantile of the recent shortfalls of the compensated
    prediction (over ``margin_window`` ticks); ``margin_sigma``: its cold start, in validation
    RMSEs (alone, without a quantile: that many spreads of the compensated errors, the earlier
    rule). ``analyser_accuracy`` (in the target's unit) joins either: the errors are measured
    against the analyser, so they cannot see the analyser's own error, which the true value
    carries; ``analyser_combination`` says how: ``sum`` (added, the earlier rule) or
    ``quadrature`` (the root of the sum of squares, as independent uncertainties combine).
    ``mean_over_ticks`` > 1: the limit is on the rolling mean over that many ticks (a permit),
    the next value held to what keeps that mean within it."""

    target: int  # index into catalog.targets
    lower: float  # -inf when absent
    upper: float  # +inf when absent
    margin_sigma: float = 0.0
    margin_quantile: float | None = None
    margin_window: int = 50
    mean_over_ticks: int = 1
    analyser_accuracy: float = 0.0
    analyser_combination: str = "sum"  # how the accuracy joins the margin: "sum" or "quadrature"


SOLVER_PASSES = 3  # at most: the first pass, its refinement, the rescaled last pass (core.qp)


@dataclass(frozen=True)
class SolverSettings:
    """OSQP settings (see config/controller.yaml). ``eps_abs``/``eps_rel`` are the first pass;
    a result whose optimality certificate exceeds ``optimality_tol`` (objective units) is refined
    to ``refine_eps`` from where it stopped. The live controller's wall-clock limit is a share of
    the tick (``time_limit_fraction_of_tick``, spread over the passes): a hold for time happens
    only when the tick itself is at risk, not because the machine is busy."""

    max_iter: int = 4000
    time_limit_fraction_of_tick: float = 0.01
    eps_abs: float = 1e-5
    eps_rel: float = 1e-5
    refine_eps: float = 1e-6
    optimality_tol: float = 1e-6
    check_dualgap: bool = False
    rho: float = 0.1
    check_termination: int = 5

    def time_limit_s(self, tick_s: float) -> float:
        """OSQP's wall-clock limit per pass for a plant of this tick."""
        return self.time_limit_fraction_of_tick * tick_s / SOLVER_PASSES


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
class StepTestDesign:
    """Test-move design. ``amplitude_moves``: each channel's amplitude in units of its move limit;
    ``switch_probability``: chance per tick that a channel flips (mean hold 1/p ticks: GBN for
    slow processes; 0.5 is PRBS-like); ``reach_moves``: how far beyond the validity region the
    solution may go meanwhile, in move limits; ``seed``: the sequence's seed (recorded)."""

    amplitude_moves: float = 1.0  # a full move limit (bench control: 0.5 identified worse gains)
    switch_probability: float = 0.3  # bench control --history-seeds: 0.1 and 0.5 identified worse
    reach_moves: float = 5.0
    seed: int = 1


@dataclass(frozen=True)
class PlantFollow:
    """When the plant counts as not following (``core.health.PlantFollowWatch``, the audit's plant
    side): a read-back further than ``tolerance_moves`` move limits from the command it should hold
    (after the fuel master's common factor is taken out), on ``scans`` scans in a row."""

    scans: int = 2
    tolerance_moves: float = 0.05


@dataclass(frozen=True)
class ControllerConfig:
    compensation_window: int | None  # S for every target; None: each target's S as training chose it
    balance: tuple[BalanceTerm, ...]
    level: tuple[LevelTerm, ...]
    move_suppression: float
    sums: tuple[SumConstraint, ...]
    outputs: tuple[OutputLimit, ...]
    move_limits: np.ndarray  # (controllables,) per tick: the catalog's, lowered where configured (0 freezes)
    solver: SolverSettings
    inputs: InputPolicy
    document: dict[str, Any]
    source: str
    catalog_sha256: str  # the catalog this configuration was validated against
    catalog_source: str
    identification: StepTestDesign = StepTestDesign()  # the test moves of mode IDENTIFY
    plant_follow: PlantFollow = PlantFollow()  # when the plant counts as not following the commands

    @property
    def sha256(self) -> str:
        return sha256_json(self.document)


def load_config(catalog: Catalog, path: str | Path | None = None) -> ControllerConfig:
    """Load ``config/controller.yaml`` (or ``path``). Raises ConfigError naming file, key and problem."""
    path = Path(path) if path is not None else DEFAULT_CONFIG_PATH
    document = load_yaml(path, "controller configuration", ConfigError)
    return config_from_document(document, catalog, str(path))


MODEL_CHOICE = "model"  # compensation_window: each target's S as training chose it on validation rows
TOP_KEYS = (
    "schema",
    "compensation_window",
    "objective",
    "constraints",
    "inputs",
    "solver",
    "identification",
    "plant_follow",
)
MAX_WEIGHT = 1e6


class _Reader:
    """Checks of one configuration document, each naming the file and the key."""

    def __init__(self, source: str, catalog: Catalog) -> None:
        self.source, self.catalog = source, catalog
        self.targets, self.controllables = list(catalog.targets), list(catalog.controllables)

    def error(self, message: str) -> ConfigError:
        return ConfigError(f"{self.source}: {message}")

    def mapping(self, value: Any, where: str, allowed: tuple[str, ...]) -> dict[str, Any]:
        """``value`` as a mapping holding only ``allowed`` keys (absent: empty)."""
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise self.error(f"{where} must be a mapping, found {type(value).__name__}")
        unknown = sorted(str(k) for k in value if k not in allowed)
        if unknown:
            raise self.error(f"{where}: unknown keys {unknown} (it takes {list(allowed)})")
        return value

    def entries(self, value: Any, where: str) -> list[Any]:
        if value is None:
            return []
        if not isinstance(value, list):
            raise self.error(f"{where} must be a list, found {type(value).__name__}")
        return value

    def number(self, value: Any, where: str, low: float, high: float, *, integer: bool = False) -> float:
        return finite_number(value, f"{self.source}: {where}", ConfigError, low, high, integer=integer)

    def positive(self, value: Any, where: str, high: float = 1e9) -> float:
        number = self.number(value, where, 0.0, high)
        if number <= 0:
            raise self.error(f"{where} must be positive, found {value!r}")
        return number

    def group(self, where: str, name: Any, role: Role) -> tuple[int, ...]:
        if name not in self.catalog.groups:
            raise self.error(
                f"{where}: unknown group {name!r} (catalog {self.catalog.source} has {sorted(self.catalog.groups)})"
            )
        group = self.catalog.groups[name]
        if group.role is not role:
            raise self.error(f"{where}: group {name!r} holds {group.role.value}s, expected {role.value}s")
        pool = self.targets if role is Role.TARGET else self.controllables
        return tuple(pool.index(m) for m in group.members)


def config_from_document(document: Any, catalog: Catalog, source: str = "<memory>") -> ControllerConfig:
    """Validate a parsed configuration against ``catalog``. Raises ConfigError naming the key."""
    read = _Reader(source, catalog)
    if not isinstance(document, dict) or document.get("schema") != CONFIG_SCHEMA:
        raise read.error(f"'schema' must be {CONFIG_SCHEMA!r} (is this a controller configuration?)")
    read.mapping(document, "the configuration", TOP_KEYS)
    configured = document.get("compensation_window", MODEL_CHOICE)
    if isinstance(configured, str) and configured != MODEL_CHOICE:
        raise read.error(
            f"compensation_window must be {MODEL_CHOICE!r} (each target's S from training) or a whole number of "
            f"ticks 1..{MAX_WINDOW}, found {configured!r}"
        )
    window = (
        None
        if configured == MODEL_CHOICE
        else int(read.number(configured, "compensation_window", 1, MAX_WINDOW, integer=True))
    )
    objective = read.mapping(document.get("objective"), "objective", ("balance", "level", "move_suppression"))
    balance, level = _balance(read, objective), _level(read, objective)
    move_suppression = read.number(
        objective.get("move_suppression", 0.0), "objective.move_suppression", 0.0, MAX_WEIGHT
    )
    constraints = read.mapping(document.get("constraints"), "constraints", ("sums", "outputs", "move_limits"))
    sums = _sums(read, constraints)
    config = ControllerConfig(
        compensation_window=window,
        balance=balance,
        level=level,
        move_suppression=move_suppression,
        sums=sums,
        outputs=_outputs(read, constraints),
        move_limits=_move_limits(read, constraints),
        solver=_solver(read, document.get("solver")),
        inputs=_input_policy(read, document.get("inputs"), sums),
        identification=_identification(read, document.get("identification")),
        plant_follow=_plant_follow(read, document.get("plant_follow")),
        document=document,
        source=source,
        catalog_sha256=catalog.sha256,
        catalog_source=catalog.source,
    )
    check_feasible(config, catalog)
    return config


def _balance(read: _Reader, objective: dict[str, Any]) -> tuple[BalanceTerm, ...]:
    terms = []
    for i, entry in enumerate(read.entries(objective.get("balance"), "objective.balance")):
        where = f"objective.balance[{i}]"
        t = read.mapping(entry, where, ("group", "weight", "scale_per_unit"))
        terms.append(
            BalanceTerm(
                read.group(where, t.get("group"), Role.TARGET),
                read.number(t.get("weight"), f"{where}.weight", 0.0, MAX_WEIGHT),
                read.positive(t.get("scale_per_unit"), f"{where}.scale_per_unit"),
                str(t.get("group")),
            )
        )
    return tuple(terms)


def _level(read: _Reader, objective: dict[str, Any]) -> tuple[LevelTerm, ...]:
    terms = []
    for i, entry in enumerate(read.entries(objective.get("level"), "objective.level")):
        where = f"objective.level[{i}]"
        t = read.mapping(entry, where, ("group", "direction", "weight", "scale_per_unit"))
        try:
            direction = Direction(t.get("direction"))
        except ValueError as err:
            raise read.error(
                f"{where}.direction must be 'maximize' or 'minimize', found {t.get('direction')!r}"
            ) from err
        terms.append(
            LevelTerm(
                read.group(where, t.get("group"), Role.TARGET),
                direction,
                read.number(t.get("weight"), f"{where}.weight", 0.0, MAX_WEIGHT),
                read.positive(t.get("scale_per_unit"), f"{where}.scale_per_unit"),
                str(t.get("group")),
            )
        )
    return tuple(terms)


def _sums(read: _Reader, constraints: dict[str, Any]) -> tuple[SumConstraint, ...]:
    sums: list[SumConstraint] = []
    for i, entry in enumerate(read.entries(constraints.get("sums"), "constraints.sums")):
        where = f"constraints.sums[{i}]"
        s = read.mapping(entry, where, ("group", "equals_signal", "band_fraction_of_current"))
        members = read.group(where, s.get("group"), Role.CONTROLLABLE)
        if any(existing.group == s["group"] for existing in sums):
            raise read.error(f"{where}: group {s['group']!r} already has a sum constraint; give each group once")
        equals, band = s.get("equals_signal"), s.get("band_fraction_of_current")
        if (equals is None) == (band is None):
            raise read.error(f"{where}: give exactly one of 'equals_signal' and 'band_fraction_of_current'")
        if equals is not None and equals not in read.catalog.index:
            raise read.error(f"{where}: equals_signal {equals!r} is not a catalog signal")
        fraction = None if band is None else read.number(band, f"{where}.band_fraction_of_current", 0.0, 1.0)
        sums.append(SumConstraint(str(s["group"]), members, equals_signal=equals, band_fraction=fraction))
    return tuple(sums)


OUTPUT_KEYS = (
    "group",
    "signal",
    "min",
    "max",
    "margin_sigma",
    "margin_quantile",
    "margin_window",
    "mean_over_ticks",
    "analyser_accuracy",
    "analyser_combination",
)
COMBINATIONS = ("sum", "quadrature")
MAX_MEAN_TICKS = 10_000


def _valid_span(read: _Reader, name: str) -> float:
    """The width of a signal's valid range in the catalog."""
    k = read.catalog.index[name]
    return float(read.catalog.valid_max[k] - read.catalog.valid_min[k])


def _outputs(read: _Reader, constraints: dict[str, Any]) -> tuple[OutputLimit, ...]:
    outputs: list[OutputLimit] = []
    rules: dict[tuple[int, str], tuple[tuple[float, float | None, int, float, str], str]] = {}
    for i, entry in enumerate(read.entries(constraints.get("outputs"), "constraints.outputs")):
        where = f"constraints.outputs[{i}]"
        o = read.mapping(entry, where, OUTPUT_KEYS)
        if "group" in o:
            indices = read.group(where, o["group"], Role.TARGET)
        elif o.get("signal") in read.targets:
            indices = (read.targets.index(o["signal"]),)
        else:
            raise read.error(f"{where}: needs a target 'group' or 'signal', found {o!r}")
        lower = read.number(o["min"], f"{where}.min", -1e12, 1e12) if "min" in o else -math.inf
        upper = read.number(o["max"], f"{where}.max", -1e12, 1e12) if "max" in o else math.inf
        if lower >= upper:
            raise read.error(f"{where}: min {lower} is not below max {upper}")
        sigma = read.number(o.get("margin_sigma", 0.0), f"{where}.margin_sigma", 0.0, 10.0)
        quantile = (
            read.number(o["margin_quantile"], f"{where}.margin_quantile", 0.5, 1.0) if "margin_quantile" in o else None
        )
        window = int(read.number(o.get("margin_window", 50), f"{where}.margin_window", 10, MAX_WINDOW, integer=True))
        accuracy = read.number(o.get("analyser_accuracy", 0.0), f"{where}.analyser_accuracy", 0.0, 1e6)
        combination = o.get("analyser_combination", "sum")
        if combination not in COMBINATIONS:
            raise read.error(f"{where}.analyser_combination must be 'sum' or 'quadrature', found {combination!r}")
        for k in indices:
            span = _valid_span(read, read.targets[k])
            if accuracy >= span / 10:  # a typo (1000 for 0.1) would make the limit one no setting meets
                raise read.error(
                    f"{where}.analyser_accuracy {accuracy:g} is a tenth or more of {read.targets[k]}'s valid range "
                    f"({span:g}): give the analyser's stated accuracy in the target's unit"
                )
        mean_over = int(
            read.number(o.get("mean_over_ticks", 1), f"{where}.mean_over_ticks", 1, MAX_MEAN_TICKS, integer=True)
        )
        if mean_over > 1 and math.isfinite(lower):
            raise read.error(f"{where}: a rolling mean (mean_over_ticks) is a ceiling: give 'max', not 'min'")
        for k in indices:
            for side, limit in (("min", lower), ("max", upper)):
                if not math.isfinite(limit):
                    continue
                rule = (sigma, quantile, window, accuracy, combination)
                seen = rules.setdefault((k, side), (rule, where))
                if seen[0] != rule:
                    raise read.error(
                        f"{where}: the {side} of {read.targets[k]} is held with another margin in {seen[1]}; "
                        "give one side of one target one margin"
                    )
            if mean_over > 1 and any(p.target == k and p.mean_over_ticks > 1 for p in outputs):
                raise read.error(f"{where}: {read.targets[k]} has a rolling mean already; give one per target")
            outputs.append(OutputLimit(k, lower, upper, sigma, quantile, window, mean_over, accuracy, combination))
    return tuple(outputs)


def _move_limits(read: _Reader, constraints: dict[str, Any]) -> np.ndarray:
    """The catalog's move limits, lowered where the configuration says (commissioning). Raising
    one is refused: the catalog is where a plant's limits are agreed and changed."""
    moves = np.array(read.catalog.max_move_per_tick, dtype=float)
    overrides = constraints.get("move_limits") or {}
    if not isinstance(overrides, dict):
        raise read.error("constraints.move_limits must map controllables to move limits")
    for name, value in overrides.items():
        if name not in read.controllables:
            raise read.error(f"constraints.move_limits: {name!r} is not a controllable")
        k = read.controllables.index(name)
        limit = read.number(value, f"constraints.move_limits.{name}", 0.0, math.inf)
        if limit > moves[k]:
            raise read.error(
                f"constraints.move_limits.{name}: {limit:g} is above the catalog's {moves[k]:g}; a limit is only "
                f"lowered here (raise it in the catalog {read.catalog.source} if the plant allows it)"
            )
        moves[k] = limit
    moves.setflags(write=False)
    return moves


SOLVER_RANGES: dict[str, tuple[float, float, bool]] = {  # low, high, whole number
    "max_iter": (1, 1_000_000, True),
    "time_limit_fraction_of_tick": (1e-6, 0.5, False),
    "eps_abs": (1e-12, 1.0, False),
    "eps_rel": (1e-12, 1.0, False),
    "refine_eps": (1e-12, 1.0, False),
    "optimality_tol": (1e-12, 1e3, False),
    "rho": (1e-9, 1e6, False),
    "check_termination": (1, 100_000, True),
}


IDENTIFICATION_RANGES = {
    "amplitude_moves": (1e-3, 1.0, False),
    "switch_probability": (1e-3, 0.5, False),
    "reach_moves": (0.0, 20.0, False),
    "seed": (0, 2**31 - 1, True),
}


def _identification(read: _Reader, document: Any) -> StepTestDesign:
    doc = read.mapping(document, "identification", tuple(IDENTIFICATION_RANGES))
    defaults = StepTestDesign()
    values: dict[str, Any] = {}
    for key, (low, high, integer) in IDENTIFICATION_RANGES.items():
        number = read.number(doc.get(key, getattr(defaults, key)), f"identification.{key}", low, high, integer=integer)
        values[key] = int(number) if integer else number
    return StepTestDesign(**values)


def _plant_follow(read: _Reader, document: Any) -> PlantFollow:
    doc = read.mapping(document, "plant_follow", ("scans", "tolerance_moves"))
    defaults = PlantFollow()
    return PlantFollow(
        scans=int(read.number(doc.get("scans", defaults.scans), "plant_follow.scans", 1, 1000, integer=True)),
        tolerance_moves=read.positive(
            doc.get("tolerance_moves", defaults.tolerance_moves), "plant_follow.tolerance_moves", 100.0
        ),
    )


LEGACY_TIME_LIMIT = "time_limit_s"  # configurations recorded before the limit was a share of the tick


def _solver(read: _Reader, document: Any) -> SolverSettings:
    doc = read.mapping(document, "solver", (*SolverSettings.__dataclass_fields__, LEGACY_TIME_LIMIT))
    if LEGACY_TIME_LIMIT in doc:
        if "time_limit_fraction_of_tick" in doc:
            raise read.error("solver: give time_limit_fraction_of_tick only (time_limit_s is its old form)")
        # an old configuration (a recording made before): the same wall-clock limit per pass
        seconds = read.number(doc[LEGACY_TIME_LIMIT], "solver.time_limit_s", 1e-4, 3600.0)
        doc = {**doc, "time_limit_fraction_of_tick": min(0.5, seconds * SOLVER_PASSES / read.catalog.tick_s)}
        del doc[LEGACY_TIME_LIMIT]
    defaults = SolverSettings()
    values: dict[str, Any] = {}
    for key, (low, high, integer) in SOLVER_RANGES.items():
        number = read.number(doc.get(key, getattr(defaults, key)), f"solver.{key}", low, high, integer=integer)
        values[key] = int(number) if integer else number
    check_dualgap = doc.get("check_dualgap", defaults.check_dualgap)
    if not isinstance(check_dualgap, bool):
        raise read.error(f"solver.check_dualgap must be true or false, found {check_dualgap!r}")
    return SolverSettings(check_dualgap=check_dualgap, **values)


INPUT_KEYS = ("critical", "max_bad_reads", "resume_after_good_ticks", "stuck_ticks", "max_age_s", "noncritical_bad")


def _input_policy(read: _Reader, document: Any, sums: tuple[SumConstraint, ...]) -> InputPolicy:
    doc = read.mapping(document, "inputs", INPUT_KEYS)
    catalog = read.catalog
    if "critical" in doc:
        critical: set[int] = set()
        for entry in read.entries(doc["critical"], "inputs.critical"):
            if entry in catalog.groups:
                critical.update(catalog.index[m] for m in catalog.groups[entry].members)
            elif entry in catalog.index:
                critical.add(catalog.index[entry])
            else:
                raise read.error(
                    f"inputs.critical: {entry!r} is neither a group nor a signal of catalog {catalog.source}"
                )
    else:  # what the controller cannot do without: targets, controllables, the signals sums follow
        critical = {catalog.index[n] for n in (*catalog.targets, *catalog.controllables)}
        critical.update(catalog.index[s.equals_signal] for s in sums if s.equals_signal)

    def count(key: str, default: int) -> int:
        return int(read.number(doc.get(key, default), f"inputs.{key}", 1, 1_000_000, integer=True))

    hold = doc.get("noncritical_bad", "hold")
    if hold not in ("hold", "drop"):
        raise read.error(f"inputs.noncritical_bad must be 'hold' or 'drop', found {hold!r}")
    return InputPolicy(
        critical=tuple(sorted(critical)),
        max_bad_reads=count("max_bad_reads", 2),
        resume_after_good_ticks=count("resume_after_good_ticks", 3),
        stuck_ticks=count("stuck_ticks", 20),
        max_age_s=read.positive(doc.get("max_age_s", 3 * catalog.tick_s), "inputs.max_age_s", 1e8),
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
            if not np.any(config.move_limits[members] > 0):
                raise ConfigError(
                    f"{config.source}: every member of group {s.group!r} has a move limit of 0, so its sum can never "
                    f"follow {s.equals_signal} when it changes"
                )
