"""Content hashes for files and JSON documents that must be verifiable later."""

from __future__ import annotations

import hashlib
import json
from typing import Any


def canonical_json(document: Any) -> str:
    """Serialise ``document`` deterministically (sorted keys, no spaces, UTF-8 safe)."""
    return json.dumps(document, sort_keys=True, separators=(",", ":"), ensure_ascii=False, allow_nan=False)


def sha256_json(document: Any) -> str:
    """SHA-256 hex digest of the canonical JSON form of ``document``."""
    return hashlib.sha256(canonical_json(document).encode("utf-8")).hexdigest()
