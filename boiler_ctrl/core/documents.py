"""Reading the YAML and JSON files the controller is given, in bounded time and memory.

Every such file is somebody's input: a size limit is checked from the file system before any byte
is read, YAML aliases are refused before anything is expanded (a few kB of ``&a [*b, *b, ...]``
grow to gigabytes), the text must be UTF-8, JSON holds no NaN or Infinity (not JSON, and the
hashes refuse them later anyway) and no nesting deeper than the recursion limit allows. Each
refusal is a ``ConfigError``-like error (the caller's class) naming the file and the problem.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import yaml

from boiler_ctrl.core.errors import BoilerCtrlError

CONFIG_MAX_BYTES = 4 * 2**20  # catalogs, configurations, params files, tag maps
MODEL_MAX_BYTES = 256 * 2**20


class _NoAliasLoader(yaml.SafeLoader):
    """A safe loader that refuses aliases: no document of ours needs them, and they are how a
    few bytes of YAML expand without bound."""

    def compose_node(self, parent: Any, index: Any) -> Any:
        if self.check_event(yaml.AliasEvent):
            event = self.peek_event()  # type: ignore[no-untyped-call]
            raise yaml.composer.ComposerError(
                None, None, f"YAML aliases (*{event.anchor}) are refused in this file", event.start_mark
            )
        return super().compose_node(parent, index)


def read_text(path: str | Path, what: str, error: type[BoilerCtrlError], max_bytes: int) -> str:
    """The file's text, refused (``error``) when it cannot be read, is larger than ``max_bytes``
    or is not UTF-8."""
    path = Path(path)
    try:
        size = path.stat().st_size
        if size > max_bytes:
            raise error(f"{path}: the {what} is too large ({size:,} bytes; at most {max_bytes:,})")
        data = path.read_bytes()
    except OSError as err:
        raise error(f"{path}: cannot read the {what}: {err.strerror or err}") from err
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise error(f"{path}: the {what} is not UTF-8 text (a binary file?): byte {err.start} is not") from err


def load_yaml(path: str | Path, what: str, error: type[BoilerCtrlError], max_bytes: int = CONFIG_MAX_BYTES) -> Any:
    """Parse a YAML file with the limits of this module. Raises ``error`` naming the file."""
    text = read_text(path, what, error, max_bytes)
    try:
        return yaml.load(text, Loader=_NoAliasLoader)
    except yaml.YAMLError as err:
        raise error(f"{path}: the {what} is not valid YAML: {err}") from err


def parse_json(text: str, source: str, error: type[BoilerCtrlError]) -> Any:
    """Parse JSON refusing NaN, Infinity and nesting too deep to handle. Raises ``error``."""

    def constant(name: str) -> Any:
        raise ValueError(f"{name} is not a number JSON allows")

    try:
        return json.loads(text, parse_constant=constant)
    except RecursionError as err:
        raise error(f"{source}: the JSON is nested too deeply") from err
    except json.JSONDecodeError as err:
        raise error(f"{source}: not valid JSON ({err})") from err
    except ValueError as err:  # from ``constant``
        raise error(f"{source}: {err}") from err


def _exponent_hint(value: Any) -> str:
    """YAML 1.1 reads ``1e-5`` or ``2.5e3`` (no point, or no sign in the exponent) as text: say how
    to write it."""
    if not isinstance(value, str) or "e" not in value.lower():
        return ""
    try:
        number = float(value)
    except ValueError:
        return ""
    mantissa, _, exponent = f"{number:e}".partition("e")
    digits = f"{float(mantissa):g}"
    digits += "" if "." in digits else ".0"
    return f" (YAML reads {value} as text: write it with a point and a signed exponent, {digits}e{int(exponent):+d})"


def finite_number(
    value: Any,
    where: str,
    error: Callable[[str], BoilerCtrlError],
    low: float = -math.inf,
    high: float = math.inf,
    *,
    integer: bool = False,
) -> float:
    """``value`` as a float inside ``[low, high]`` (an int when ``integer``), else ``error`` naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise error(f"{where} must be a finite number, found {value!r}{_exponent_hint(value)}")
    if integer and not (isinstance(value, int) or float(value).is_integer()):
        raise error(f"{where} must be a whole number, found {value!r}")
    if not low <= value <= high:
        raise error(f"{where} must lie in [{low:g}, {high:g}], found {value!r}")
    return float(value)
