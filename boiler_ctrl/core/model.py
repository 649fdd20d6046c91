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

from boiler_ctrl.core.catalog import Catalog
from boiler_ctrl.core.errors import ModelError
from boiler_ctrl.core.features import DataType, FeatureLayout
from boiler_ctrl.core.hashing import sha256_json

MODEL_SCHEMA = "boiler_ctrl.model/1"
VALIDITY_QUANTILE = 0.005


@dataclass(frozen=True)
class TargetFit:
    """What training found for one target: hyperparameters and validation metrics."""

    c: float
    epsilon: float
    validation_mse: float
    validation_mape_pct: float


@dataclass(frozen=True)
class ValidityRegion:
    """Where the model was identified: per controllable, and per controllable group's sum, the
    range the training data covered (0.5 to 99.5 percentiles). A linear model learned from base
    control knows nothing of what lies beyond, so the optimizer does not leave this region."""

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
    def from_document(cls, document: dict[str, Any], controllables: tuple[str, ...]) -> ValidityRegion:
        ranges = document["controllables"]
        return cls(
            lower=np.array([float(ranges[n][0]) for n in controllables]),
            upper=np.array([float(ranges[n][1]) for n in controllables]),
            group_sums={str(g): (float(v[0]), float(v[1])) for g, v in document["group_sums"].items()},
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

    def predict(self, features: np.ndarray) -> np.ndarray:
        """(n, features) or (features,) -> (n, targets) or (targets,)."""
        return np.asarray(features @ self.weights.T + self.intercepts)

    def document(self) -> dict[str, Any]:
        body: dict[str, Any] = {
            "schema": MODEL_SCHEMA,
            "catalog": {"sha256": self.catalog_sha256, "names": list(self.catalog_names)},
            "data_type": self.layout.data_type.value,
            "lags": self.layout.lags,
            "features": list(self.layout.names),
            "targets": [
                {
                    "name": name,
                    "weights": [float(w) for w in self.weights[i]],
                    "intercept": float(self.intercepts[i]),
                    "hyperparameters": {"C": fit.c, "epsilon": fit.epsilon},
                    "validation": {"mse": fit.validation_mse, "mape_pct": fit.validation_mape_pct},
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

    def check_catalog(self, catalog: Catalog, source: str = "model") -> None:
        """Raise ModelError unless the model was trained for exactly this catalog's signals."""
        if tuple(self.catalog_names) != catalog.names:
            missing = sorted(set(catalog.names) - set(self.catalog_names))
            extra = sorted(set(self.catalog_names) - set(catalog.names))
            raise ModelError(
                f"{source}: trained for another catalog (signals missing from the model: {missing}, "
                f"unknown to catalog {catalog.source}: {extra})"
            )
        if tuple(self.targets) != catalog.targets:
            raise ModelError(f"{source}: the model's targets differ from catalog {catalog.source}")
        self.layout.check_catalog(catalog, source)


def save_model(model: LinearModelSet, path: Path) -> str:
    """Write the model as JSON; returns its SHA-256."""
    document = model.document()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.partial")
    tmp.write_text(json.dumps(document, indent=1, allow_nan=False) + "\n", encoding="utf-8")
    tmp.replace(path)
    return str(document["sha256"])


def model_from_json_text(text: str, source: str) -> LinearModelSet:
    """Parse, check schema and hash, and build the model. Raises ModelError naming ``source``."""
    try:
        document = json.loads(text)
    except json.JSONDecodeError as err:
        raise ModelError(f"{source}: not valid JSON ({err})") from err
    if not isinstance(document, dict) or document.get("schema") != MODEL_SCHEMA:
        found = document.get("schema") if isinstance(document, dict) else type(document).__name__
        raise ModelError(f"{source}: not a boiler_ctrl model file (schema {found!r}, expected {MODEL_SCHEMA!r})")
    stated = document.pop("sha256", None)
    actual = sha256_json(document)
    if stated != actual:
        raise ModelError(
            f"{source}: content hash mismatch (file says {stated}, content is {actual}): altered or corrupt"
        )
    try:
        layout = FeatureLayout.from_names(DataType(document["data_type"]), int(document["lags"]), document["features"])
        targets = document["targets"]
        weights = np.array([t["weights"] for t in targets], dtype=np.float64)
        intercepts = np.array([t["intercept"] for t in targets], dtype=np.float64)
        fits = tuple(
            TargetFit(
                c=float(t["hyperparameters"]["C"]),
                epsilon=float(t["hyperparameters"]["epsilon"]),
                validation_mse=float(t["validation"]["mse"]),
                validation_mape_pct=float(t["validation"]["mape_pct"]),
            )
            for t in targets
        )
        model = LinearModelSet(
            targets=tuple(str(t["name"]) for t in targets),
            layout=layout,
            weights=weights,
            intercepts=intercepts,
            fits=fits,
            catalog_sha256=str(document["catalog"]["sha256"]),
            catalog_names=tuple(document["catalog"]["names"]),
            validity=ValidityRegion.from_document(document["validity"], layout.controllables),
            training=dict(document.get("training", {})),
        )
    except (KeyError, TypeError, ValueError) as err:
        raise ModelError(f"{source}: malformed model file ({type(err).__name__}: {err})") from err
    if not (np.isfinite(model.weights).all() and np.isfinite(model.intercepts).all()):
        raise ModelError(f"{source}: the model holds non-finite coefficients")
    return model


def load_model(path: Path, catalog: Catalog | None = None) -> LinearModelSet:
    """Load and verify a model file; with ``catalog``, also refuse a model made for another one."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as err:
        raise ModelError(f"{path}: cannot read model file: {err.strerror or err}") from err
    model = model_from_json_text(text, str(path))
    if catalog is not None:
        model.check_catalog(catalog, str(path))
    return model


def mape_pct(actual: np.ndarray, predicted: np.ndarray) -> float:
    """Mean absolute percentage error (%), ignoring actual values at zero."""
    actual = np.asarray(actual, dtype=float)
    nonzero = np.abs(actual) > 1e-9
    if not nonzero.any():
        return math.nan
    return float(np.mean(np.abs((actual[nonzero] - predicted[nonzero]) / actual[nonzero])) * 100.0)
