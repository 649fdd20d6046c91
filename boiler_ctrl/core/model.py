"""The model file: one affine map per target, in engineering units, as hashed JSON.

``target = weights @ features + intercept``; feature scaling is already folded into the weights,
so the run time needs numpy and nothing else. The file carries its schema, the catalog it was
trained for (name list and hash), the feature names, the training window, the validation metrics
and a SHA-256 of its own content (everything except the ``sha256`` field, as canonical JSON).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.core.catalog import Catalog, catalog_from_document, load_catalog
from boiler_ctrl.core.compensator import MAX_WINDOW
from boiler_ctrl.core.documents import MODEL_MAX_BYTES, finite_number, parse_json, read_text
from boiler_ctrl.core.errors import CatalogError, ModelError
from boiler_ctrl.core.features import DataType, FeatureLayout
from boiler_ctrl.core.hashing import sha256_json
from boiler_ctrl.core.names import name_list

MODEL_SCHEMA = "boiler_ctrl.model/2"  # /2: the verdict on a test block, S per target
VALIDITY_QUANTILE = 0.005


@dataclass(frozen=True)
class TargetFit:
    """What training found for one target: the choice (hyperparameters, compensation window S)
    made on the validation rows, and the verdict on the verdict rows (the training's
    ``verdict``: a test block neither fit nor choice touched), persistence and ridge on those."""

    c: float
    epsilon: float
    validation_mse: float  # the chosen fit, uncompensated, on the validation rows (selection score)
    validation_mape_pct: float
    persistence_mse: float = math.nan  # on the verdict rows (unknown: NaN)
    ridge_mse: float = math.nan
    duality_gap: float = math.nan  # the fit's certified relative duality gap
    verdict_mse: float = math.nan  # the model as it runs (compensated with its S) on the verdict rows
    verdict_uncompensated_mse: float = math.nan
    compensation_window: int | None = None  # S chosen per target, 0 = off (None: not chosen by training)
    c_searched: tuple[float, ...] = ()  # the Cs tried (at the chosen epsilon), ascending
    epsilon_searched: tuple[float, ...] = ()

    @property
    def beats_persistence(self) -> bool:
        """Lower verdict MSE than "next value = current value" on the same rows (False when unknown)."""
        return bool(self.verdict_mse < self.persistence_mse)

    @property
    def interior(self) -> bool:
        """The chosen C lies strictly inside the Cs tried, and epsilon below the largest tried
        (an optimum on the edge of a grid that could not grow further may lie beyond it)."""
        if not self.c_searched:
            return False
        c_inside = self.c_searched[0] < self.c < self.c_searched[-1]
        return c_inside and (len(self.epsilon_searched) <= 1 or self.epsilon < self.epsilon_searched[-1])


@dataclass(frozen=True)
class ValidityRegion:
    """Where the model was identified: per controllable, and per controllable group's sum, the
    range the training data covered (0.5 to 99.5 percentiles, of all rows and of each source's
    own). A linear model learned from base control knows nothing of what lies beyond, so the
    optimizer does not leave this region."""

    lower: np.ndarray  # (controllables,)
    upper: np.ndarray
    group_sums: dict[str, tuple[float, float]]

    def document(self, controllables: tuple[str, ...]) -> dict[str, Any]:
        return {
            "quantiles": [VALIDITY_QUANTILE, 1.0 - VALIDITY_QUANTILE],
            "controllables": {
                n: [float(lo), float(hi)] for n, lo, hi in zip(controllables, self.lower, self.upper, strict=True)
            },
            "group_sums": {g: [float(lo), float(hi)] for g, (lo, hi) in self.group_sums.items()},
        }

    @classmethod
    def from_document(
        cls, document: dict[str, Any], controllables: tuple[str, ...], source: str = "model"
    ) -> ValidityRegion:
        """Raises ModelError for a range that is not ``[lower, upper]`` of finite numbers in order."""

        def pair(value: Any, where: str) -> tuple[float, float]:
            if not (isinstance(value, list) and len(value) == 2):
                raise ModelError(f"{source}: validity {where} must be [lower, upper], found {value!r}")
            low, high = (finite_number(v, f"{source}: validity {where}", ModelError, -1e12, 1e12) for v in value)
            if low > high:
                raise ModelError(f"{source}: validity {where} is inverted ([{low:g}, {high:g}])")
            return low, high

        ranges = document["controllables"]
        bounds = [pair(ranges[n], n) for n in controllables]
        return cls(
            lower=np.array([b[0] for b in bounds]),
            upper=np.array([b[1] for b in bounds]),
            group_sums={str(g): pair(v, f"sum of {g}") for g, v in document["group_sums"].items()},
        )

    def check_catalog(self, catalog: Catalog, source: str) -> None:
        """Refuse a region the catalog's bounds leave empty: the model was identified nowhere the
        plant may go."""
        lower, upper = catalog.controllable_lower, catalog.controllable_upper
        for k in np.flatnonzero((self.lower > upper) | (self.upper < lower)):
            name = catalog.controllables[int(k)]
            raise ModelError(
                f"{source}: validity of {name} [{self.lower[k]:g}, {self.upper[k]:g}] lies outside its bounds "
                f"[{lower[k]:g}, {upper[k]:g}]: an empty validity region"
            )
        for group, (low, high) in self.group_sums.items():
            if group not in catalog.groups:
                continue
            members = np.array([catalog.controllables.index(m) for m in catalog.groups[group].members])
            reach = float(lower[members].sum()), float(upper[members].sum())
            if low > reach[1] or high < reach[0]:
                raise ModelError(
                    f"{source}: validity of the sum of {group} [{low:g}, {high:g}] lies outside what the bounds allow "
                    f"[{reach[0]:g}, {reach[1]:g}]: an empty validity region"
                )


@dataclass(frozen=True)
class LinearModelSet:
    """Affine predictors of every target from one shared feature layout.

    ``weights`` has shape (targets, features), ``intercepts`` (targets,).
    """

    targets: tuple[str, ...]
    layout: FeatureLayout
    weights: np.ndarray
    intercepts: np.ndarray
    fits: tuple[TargetFit, ...]
    catalog_sha256: str
    catalog_names: tuple[str, ...]
    validity: ValidityRegion
    training: dict[str, Any] = field(default_factory=dict)
    catalog_document: dict[str, Any] | None = None  # the catalog trained for, whole (older files: None)

    def __post_init__(self) -> None:
        expected = (len(self.targets), len(self.layout.names))
        if self.weights.shape != expected or self.intercepts.shape != (len(self.targets),):
            raise ModelError(
                f"model arrays have shapes {self.weights.shape}/{self.intercepts.shape}, expected {expected}"
            )
        if len(self.fits) != len(self.targets):
            raise ModelError("model needs one fit record per target")
        self.weights.setflags(write=False)
        self.intercepts.setflags(write=False)

    @property
    def no_better_than_persistence(self) -> tuple[str, ...]:
        """The targets whose fit did not beat persistence on its test rows."""
        return tuple(name for name, fit in zip(self.targets, self.fits, strict=True) if not fit.beats_persistence)

    @property
    def parent_sha256(self) -> str:
        """The model this one was re-identified from (``train --previous``); "" when none."""
        region = self.training.get("region", {})
        return str(region.get("previous_model_sha256", "")) if isinstance(region, dict) else ""

    def predict(self, features: np.ndarray) -> np.ndarray:
        """(n, features) or (features,) -> (n, targets) or (targets,)."""
        return np.asarray(features @ self.weights.T + self.intercepts)

    def document(self) -> dict[str, Any]:
        body: dict[str, Any] = {
            "schema": MODEL_SCHEMA,
            "catalog": {
                "sha256": self.catalog_sha256,
                "names": list(self.catalog_names),
                **({"document": self.catalog_document} if self.catalog_document is not None else {}),
            },
            "data_type": self.layout.data_type.value,
            "lags": self.layout.lags,
            "features": list(self.layout.names),
            "targets": [
                {
                    "name": name,
                    "weights": [float(w) for w in self.weights[i]],
                    "intercept": float(self.intercepts[i]),
                    "hyperparameters": {
                        "C": fit.c,
                        "epsilon": fit.epsilon,
                        "C_searched": list(fit.c_searched),
                        "epsilon_searched": list(fit.epsilon_searched),
                        "interior": fit.interior,
                    },
                    "compensation": {"window": fit.compensation_window},
                    "validation": {"mse": fit.validation_mse, "mape_pct": fit.validation_mape_pct},
                    "verdict": {
                        "mse": _json_number(fit.verdict_mse),
                        "uncompensated_mse": _json_number(fit.verdict_uncompensated_mse),
                        "persistence_mse": _json_number(fit.persistence_mse),
                        "ridge_mse": _json_number(fit.ridge_mse),
                        "beats_persistence": fit.beats_persistence,
                    },
                    "fit": {"duality_gap": _json_number(fit.duality_gap)},
                }
                for i, (name, fit) in enumerate(zip(self.targets, self.fits, strict=True))
            ],
            "validity": self.validity.document(self.layout.controllables),
            "training": self.training,
        }
        body["sha256"] = sha256_json(body)
        return body

    @property
    def sha256(self) -> str:
        return str(self.document()["sha256"])

    def catalog(self, source: str) -> Catalog | None:
        """The catalog the model was trained for, when the file carries it. Raises ModelError."""
        if self.catalog_document is None:
            return None
        try:
            return catalog_from_document(self.catalog_document, source=f"{source} (the catalog it was trained for)")
        except CatalogError as err:
            raise ModelError(f"{source}: the catalog inside the model file is not valid: {err}") from err

    def check_catalog(self, catalog: Catalog, source: str = "model") -> None:
        """Raise ModelError unless the model was trained for exactly this catalog's signals."""
        if tuple(self.catalog_names) != catalog.names:
            missing = sorted(set(catalog.names) - set(self.catalog_names))
            extra = sorted(set(self.catalog_names) - set(catalog.names))
            raise ModelError(
                f"{source}: trained for another catalog (signals missing from the model: {name_list(missing)}; "
                f"unknown to catalog {catalog.source}: {name_list(extra)})"
            )
        if tuple(self.targets) != catalog.targets:
            raise ModelError(f"{source}: the model's targets differ from catalog {catalog.source}")
        self.layout.check_catalog(catalog, source)
        self.validity.check_catalog(catalog, source)


def save_model(model: LinearModelSet, path: Path) -> str:
    """Write the model as JSON; returns its SHA-256."""
    document = model.document()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(document, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(path)
    return str(document["sha256"])


MAX_COEFFICIENT = 1e9  # |weight| in engineering units: anything larger is not a model of a boiler
MAX_LAGS = 50


def model_from_json_text(text: str, source: str) -> LinearModelSet:
    """Parse, check schema, hash and contents, and build the model. Raises ModelError naming
    ``source`` and the key that is wrong."""
    document = parse_json(text, source, ModelError)
    if not isinstance(document, dict) or document.get("schema") != MODEL_SCHEMA:
        found = document.get("schema") if isinstance(document, dict) else type(document).__name__
        if found == "boiler_ctrl.model/1":
            raise ModelError(
                f"{source}: a model file of the older schema {found!r} (validation-row verdicts, one S for all); "
                f"this version reads {MODEL_SCHEMA!r}: train it again from its history"
            )
        raise ModelError(f"{source}: not a boiler_ctrl model file (schema {found!r}, expected {MODEL_SCHEMA!r})")
    stated = document.pop("sha256", None)
    actual = sha256_json(document)
    if stated != actual:
        raise ModelError(
            f"{source}: content hash mismatch (file says {stated}, content is {actual}): altered or corrupt"
        )
    try:
        return _model_from_document(document, source)
    except ModelError as err:
        if str(err).startswith(source):
            raise
        raise ModelError(f"{source}: {err}") from err
    except (KeyError, TypeError, ValueError, AttributeError, IndexError) as err:
        raise ModelError(f"{source}: malformed model file ({type(err).__name__}: {err})") from err


def _model_from_document(document: dict[str, Any], source: str) -> LinearModelSet:
    def error(message: str) -> ModelError:
        return ModelError(message)

    def numbers(values: Any, where: str, bound: float) -> np.ndarray:
        if not isinstance(values, list):
            raise ModelError(f"{source}: {where} must be a list of numbers")
        return np.array(
            [finite_number(v, f"{source}: {where}[{i}]", error, -bound, bound) for i, v in enumerate(values)]
        )

    lags = int(finite_number(document["lags"], f"{source}: lags", error, 0, MAX_LAGS, integer=True))
    layout = FeatureLayout.from_names(DataType(document["data_type"]), lags, list(document["features"]))
    targets = document["targets"]
    if not isinstance(targets, list) or not targets:
        raise ModelError(f"{source}: 'targets' must be a non-empty list")
    weights = np.vstack(
        [numbers(t["weights"], f"targets[{k}].weights", MAX_COEFFICIENT) for k, t in enumerate(targets)]
    )
    intercepts = numbers([t["intercept"] for t in targets], "targets[].intercept", 1e12)
    fits = tuple(
        TargetFit(
            c=float(t["hyperparameters"]["C"]),
            epsilon=float(t["hyperparameters"]["epsilon"]),
            validation_mse=float(t["validation"]["mse"]),
            validation_mape_pct=float(t["validation"]["mape_pct"]),
            persistence_mse=_number_or_nan(t["verdict"].get("persistence_mse")),
            ridge_mse=_number_or_nan(t["verdict"].get("ridge_mse")),
            duality_gap=_number_or_nan(t.get("fit", {}).get("duality_gap")),
            verdict_mse=_number_or_nan(t["verdict"].get("mse")),
            verdict_uncompensated_mse=_number_or_nan(t["verdict"].get("uncompensated_mse")),
            compensation_window=_window(t["compensation"].get("window"), f"{source}: targets[{k}].compensation"),
            c_searched=tuple(float(v) for v in t["hyperparameters"].get("C_searched", [])),
            epsilon_searched=tuple(float(v) for v in t["hyperparameters"].get("epsilon_searched", [])),
        )
        for k, t in enumerate(targets)
    )
    return LinearModelSet(
        targets=tuple(str(t["name"]) for t in targets),
        layout=layout,
        weights=weights,
        intercepts=intercepts,
        fits=fits,
        catalog_sha256=str(document["catalog"]["sha256"]),
        catalog_names=tuple(str(n) for n in document["catalog"]["names"]),
        validity=ValidityRegion.from_document(document["validity"], layout.controllables, source),
        training=dict(document.get("training", {})),
        catalog_document=document["catalog"].get("document"),
    )


def load_model(path: Path, catalog: Catalog | None = None) -> LinearModelSet:
    """Load and verify a model file; with ``catalog``, also refuse a model made for another one."""
    path = Path(path)
    model = model_from_json_text(read_text(path, "model file", ModelError, MODEL_MAX_BYTES), str(path))
    if catalog is not None:
        model.check_catalog(catalog, str(path))
    return model


def _window(value: Any, where: str) -> int | None:
    if value is None:
        return None
    return int(finite_number(value, where, ModelError, 0, MAX_WINDOW, integer=True))


def _json_number(value: float) -> float | None:
    """JSON has no NaN: an unknown metric is null."""
    return None if not math.isfinite(value) else float(value)


def _number_or_nan(value: Any) -> float:
    return math.nan if value is None else float(value)


def mape_pct(actual: np.ndarray, predicted: np.ndarray) -> float:
    """Mean absolute percentage error (%), ignoring actual values at zero."""
    actual = np.asarray(actual, dtype=float)
    nonzero = np.abs(actual) > 1e-9
    if not nonzero.any():
        return math.nan
    return float(np.mean(np.abs((actual[nonzero] - predicted[nonzero]) / actual[nonzero])) * 100.0)


def resolve_catalog(
    catalog_path: str | Path | None, model_path: str | Path | None, model: LinearModelSet | None = None
) -> Catalog:
    """The catalog a node runs on: the one named, else the one inside the model file (``model``,
    when it is loaded already), else the default ``config/signals.yaml`` (model files written
    before they carried their catalog).

    Raises CatalogError or ModelError naming the file.
    """
    if catalog_path:
        return load_catalog(catalog_path)
    if model_path:
        embedded = (model or load_model(Path(model_path))).catalog(str(model_path))
        if embedded is not None:
            return embedded
    return load_catalog(None)
