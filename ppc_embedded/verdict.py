"""Verdict records: what ``ppc check`` (or ``ppc tune``, ``ppc campaign``) concluded about a config.

A record ``NAME.verdict.json`` lives beside ``NAME.yaml``. It holds the SHA-256 digest of the
validated config's content (:func:`config_digest`: canonical JSON of ``PlatoonConfig.raw``, so
comments and layout do not matter but any value does, the tick rate included), the verdict, the
rate it was reached at, the funnel margins and seeds of the evidence, and the library version.
A node calls :func:`verify_verdict` at start-up: standard library only, a file read and a hash,
so it takes milliseconds on a vehicle's computer and needs neither numpy nor the simulator.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from ppc_embedded.config import PlatoonConfig

__all__ = [
    "RECORD_SUFFIX",
    "Verdict",
    "config_digest",
    "record_path",
    "verify_verdict",
    "write_verdict",
]

RECORD_SUFFIX = ".verdict.json"
FORMAT = 1


@dataclass(frozen=True)
class Verdict:
    """Whether a node may start with a config, and why (one line)."""

    ok: bool
    message: str


def _version() -> str:
    from ppc_embedded import __version__

    return __version__


def config_digest(config: PlatoonConfig) -> str:
    """SHA-256 (hex) of the canonical JSON of ``config.raw`` (keys sorted, no spaces)."""
    text = json.dumps(config.raw, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def record_path(config_path: str | Path) -> Path:
    """``dir/NAME.verdict.json`` for ``dir/NAME.yaml`` (or ``.yml``)."""
    path = Path(config_path)
    stem = path.name.removesuffix(path.suffix) if path.suffix in (".yaml", ".yml") else path.name
    return path.with_name(stem + RECORD_SUFFIX)


def _finite(values: Sequence[float]) -> list[float | None]:
    return [float(v) if math.isfinite(v) else None for v in values]


def write_verdict(
    config: PlatoonConfig,
    *,
    ok: bool,
    rate_hz: float,
    margins: Sequence[float],
    seeds: Sequence[int],
    evidence: str,
    path: str | Path | None = None,
) -> Path:
    """Write the record of a verdict on ``config`` (default beside ``config.source``)."""
    target = Path(path) if path is not None else record_path(config.source)
    record = {
        "format": FORMAT,
        "config": Path(config.source).name,
        "digest": config_digest(config),
        "ok": bool(ok),
        "rate_hz": float(rate_hz),
        "margins": _finite(margins),
        "seeds": [int(s) for s in seeds],
        "evidence": evidence,
        "library": _version(),
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    temporary = target.with_name(target.name + ".tmp")
    temporary.write_text(json.dumps(record, indent=2) + "\n", encoding="utf-8")
    temporary.replace(target)  # atomic: a reader never sees half a record
    return target


def verify_verdict(config: PlatoonConfig, path: str | Path | None = None) -> Verdict:
    """Is there an OK record for exactly this config (content and rate) and library version?"""
    target = Path(path) if path is not None else record_path(config.source)
    remedy = f"run `ppc check {config.source}` (it writes {target.name} when the verdict is OK)"
    try:
        record = json.loads(target.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return Verdict(False, f"no verdict record {target}: {remedy}")
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        return Verdict(False, f"verdict record {target} is unreadable ({exc}): {remedy}")
    if not isinstance(record, dict):
        return Verdict(False, f"verdict record {target} is not a JSON object: {remedy}")
    rate = record.get("rate_hz")
    if rate != config.rate_hz:
        return Verdict(
            False,
            f"{target.name} is a verdict at {rate} Hz, the config runs at {config.rate_hz:g} Hz: "
            + remedy,
        )
    if record.get("digest") != config_digest(config):
        return Verdict(False, f"{config.source} changed since {target.name} was written: {remedy}")
    if record.get("library") != _version():
        return Verdict(
            False,
            f"{target.name} was written by ppc-embedded {record.get('library')}, this is "
            f"{_version()}: {remedy}",
        )
    evidence = record.get("evidence", "?")
    if record.get("ok") is not True:
        return Verdict(False, f"{target.name}: the verdict is NO ({evidence}); see `ppc check`")
    return Verdict(True, f"{target.name}: OK at {rate:g} Hz ({evidence}, {record.get('written')})")
