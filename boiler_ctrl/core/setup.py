"""The controller's setup: catalog, configuration and model, validated together once and passed
down as one record.

Everything a tick needs that does not change while the controller runs is here, derived once:
the controllables' limits (one tolerance, one check), the model's affine split and validity
region, and the hashes that identify the three in a recording. The launcher builds it once and
hands it to the nodes it starts, the audit builds it from a recording's attachments, the twin and
the benchmarks from files.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from boiler_ctrl.core.catalog import Catalog, catalog_from_document
from boiler_ctrl.core.config import ControllerConfig, config_from_document, load_config
from boiler_ctrl.core.documents import MODEL_MAX_BYTES, read_text
from boiler_ctrl.core.errors import ConfigError, ModelError
from boiler_ctrl.core.model import LinearModelSet, ValidityRegion, model_from_json_text, resolve_catalog
from boiler_ctrl.core.predictor import AffineModel

LIMIT_TOL = 1e-9  # engineering units: a value this close to a limit is on it (rounding, not a move)


@dataclass(frozen=True)
class ControllableLimits:
    """Bounds and per-tick move limits of the controllables, with the one tolerance they are held to.

    ``max_move`` is the configured limit (the catalog's, lowered where the configuration says);
    a limit of 0 freezes a controllable. :attr:`move_scale` is what moves are measured in: the
    move limit, or the signal's own unit for a frozen one (which cannot move anyway).
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    max_move: np.ndarray
    tolerance: float = LIMIT_TOL

    @cached_property
    def move_scale(self) -> np.ndarray:
        scale = np.where(self.max_move > 0, self.max_move, 1.0)
        scale.setflags(write=False)
        return scale

    def outside_bounds(self, values: np.ndarray) -> np.ndarray:
        """Per value (or per row of values), True where it lies outside its bounds (NaN: outside)."""
        values = np.asarray(values, dtype=float)
        return ~((values >= self.lower - self.tolerance) & (values <= self.upper + self.tolerance))

    def over_move(self, values: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """True where ``values`` lie more than a move limit from ``reference``; a reference not
        known (NaN: not reported) constrains nothing."""
        with np.errstate(invalid="ignore"):
            return np.asarray(np.abs(np.asarray(values, dtype=float) - reference) > self.max_move + self.tolerance)

    def violation(self, values: np.ndarray, reference: np.ndarray | None = None, what: str = "") -> str:
        """Empty when ``values`` lie in bounds and (with ``reference``) within one move of it;
        else the first problem in words. ``what`` says what the reference is."""
        values = np.asarray(values, dtype=float)
        if values.shape != self.lower.shape or not np.isfinite(values).all():
            return "wrong length or non-finite values"
        for k in np.flatnonzero(self.outside_bounds(values)):
            return f"{self.names[k]} = {values[k]:.6g} outside [{self.lower[k]:g}, {self.upper[k]:g}]"
        return "" if reference is None else self.move_violation(values, reference, what)

    def move_violation(self, values: np.ndarray, reference: np.ndarray, what: str = "") -> str:
        """The first move over its limit from ``reference``, in words; empty when none."""
        for k in np.flatnonzero(self.over_move(values, reference)):
            return f"{self.names[k]} moves {values[k] - reference[k]:+.6g}{what}, limit {self.max_move[k]:g}"
        return ""

    def violating_rows(self, commands: np.ndarray, previous: np.ndarray) -> int:
        """How many of ``commands`` (n, controllables) lie outside bounds or move more than a
        limit from ``previous`` (n, controllables)."""
        if np.asarray(commands).size == 0:
            return 0
        bad = self.outside_bounds(commands) | self.over_move(commands, previous)
        return int(np.any(bad, axis=1).sum())


@dataclass(frozen=True)
class ControllerSetup:
    """Catalog, configuration and model of one controller, checked against each other.

    Build it with :func:`setup_of` (records already loaded) or :func:`load_setup` (files).
    ``model_text`` is the model file as it was read: recordings attach and announce it byte for
    byte, so an audit can check the file the controller ran, not a re-serialisation of it.
    """

    catalog: Catalog
    config: ControllerConfig
    model: LinearModelSet
    model_text: str
    limits: ControllableLimits
    affine: AffineModel

    @property
    def gain(self) -> np.ndarray:
        """(targets, controllables): the model's constant gain of the next tick's targets."""
        return self.affine.gain

    @property
    def validity(self) -> ValidityRegion:
        return self.model.validity

    @cached_property
    def u_cols(self) -> np.ndarray:
        """Columns of the controllables in a catalog-ordered frame."""
        return self.catalog.columns(self.catalog.controllables)

    @cached_property
    def y_cols(self) -> np.ndarray:
        """Columns of the targets in a catalog-ordered frame."""
        return self.catalog.columns(self.catalog.targets)

    @cached_property
    def model_sha256(self) -> str:
        return self.model.sha256

    @property
    def config_sha256(self) -> str:
        return self.config.sha256

    @property
    def catalog_sha256(self) -> str:
        return self.catalog.sha256

    @cached_property
    def documents(self) -> dict[str, Any]:
        """The controller configuration and the catalog as loaded (what a recording attaches)."""
        return {"controller": self.config.document, "catalog": dict(self.catalog.document)}


def limits_of(catalog: Catalog, config: ControllerConfig) -> ControllableLimits:
    return ControllableLimits(
        catalog.controllables, catalog.controllable_lower, catalog.controllable_upper, config.move_limits
    )


def setup_of(
    catalog: Catalog, config: ControllerConfig, model: LinearModelSet, model_text: str | None = None
) -> ControllerSetup:
    """The three checked together. Raises ModelError for a model of another catalog, ConfigError
    for a configuration of another one."""
    model.check_catalog(catalog, "model")
    if config.catalog_sha256 != catalog.sha256:
        raise ConfigError(
            f"{config.source}: validated against catalog {config.catalog_source}, not {catalog.source}; "
            "load the configuration for the catalog the model runs on"
        )
    text = model_text if model_text is not None else _model_text(model)
    return ControllerSetup(catalog, config, model, text, limits_of(catalog, config), AffineModel(model, catalog))


def _model_text(model: LinearModelSet) -> str:
    import json

    return json.dumps(model.document(), indent=1, allow_nan=False) + "\n"


def load_setup(
    model_path: str | Path, catalog_path: str | Path | None = None, config_path: str | Path | None = None
) -> ControllerSetup:
    """Read and check the model file, the catalog (the one named, else the one inside the model
    file, else ``config/signals.yaml``) and the configuration (default ``config/controller.yaml``).
    Raises BoilerCtrlError naming the file and the problem."""
    model_path = Path(model_path)
    if not model_path.is_file():
        raise ModelError(f"{model_path}: no such model file (make one with 'boiler-ctrl train')")
    text = read_text(model_path, "model file", ModelError, MODEL_MAX_BYTES)
    model = model_from_json_text(text, str(model_path))
    catalog = resolve_catalog(catalog_path, model_path, model)
    model.check_catalog(catalog, str(model_path))
    try:
        config = load_config(catalog, config_path)
    except ConfigError as err:
        if config_path is not None:
            raise
        raise ConfigError(
            f"{err}\n  the default configuration does not fit the catalog {catalog.source} (plant "
            f"{catalog.plant!r}): pass --config with the controller configuration written for that plant"
        ) from err
    return setup_of(catalog, config, model, text)


def setup_from_documents(model_text: str, documents: Any, source: str) -> ControllerSetup:
    """A setup from what a recording carries: the model file's text and the configuration
    attachment ``{"controller": ..., "catalog": ...}``. Raises BoilerCtrlError naming ``source``."""
    if not isinstance(documents, dict) or not {"controller", "catalog"} <= set(documents):
        raise ConfigError(f"{source}: the configuration attachment needs 'controller' and 'catalog'")
    catalog = catalog_from_document(documents["catalog"], source=f"{source} catalog")
    config = config_from_document(documents["controller"], catalog, source=f"{source} configuration")
    model = model_from_json_text(model_text, f"{source} model")
    model.check_catalog(catalog, f"{source} model")
    return setup_of(catalog, config, model, model_text)
