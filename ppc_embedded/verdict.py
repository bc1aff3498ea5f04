"""Verdict records: what ``ppc campaign`` (or ``ppc check``, ``ppc tune``) concluded about a config.

A record ``NAME.verdict.json`` lives beside ``NAME.yaml``. It holds the SHA-256 digest of the
validated config's content (:func:`config_digest`: canonical JSON of ``PlatoonConfig.raw``, so
comments and layout do not matter but any value does, the tick rate included), the verdict, the
rate it was reached at, the funnel margins and seeds of the evidence, and the library version.
A node calls :func:`verify_verdict` at start-up: standard library only, a file read and a hash,
so it takes milliseconds on a vehicle's computer and needs neither numpy nor the simulator.

Two kinds of evidence (``kind``): ``campaign``, a certificate (``ppc campaign --verdict`` or
``--certify``: the record names every campaign, its scenario space, runs, violations, the
Clopper-Pearson bound and the target; ``verdict`` is ``OK``, ``NO`` or ``INSUFFICIENT``, not
enough runs for the target), and ``check``, the quick check of a few seeds (``ppc check``, ``ppc
tune``). A check never replaces the campaign record of the same config (:class:`CertificateKept`).
``purpose`` is ``vehicle`` or ``research`` (set by the certification of the shipped configs: the
paper's reproductions); a node refuses a research config whatever its verdict.
"""

from __future__ import annotations

import hashlib
import json
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from ppc_embedded.config import ConfigError, PlatoonConfig

__all__ = [
    "KINDS",
    "PURPOSES",
    "RECORD_SUFFIX",
    "CertificateKept",
    "Verdict",
    "config_digest",
    "read_record",
    "record_path",
    "verify_verdict",
    "write_verdict",
]

RECORD_SUFFIX = ".verdict.json"
FORMAT = 2  # 1: before issue 20 (no kind, purpose, verdict, campaigns): read as a check
KINDS = ("check", "campaign")
PURPOSES = ("vehicle", "research")
VERDICTS = ("OK", "NO", "INSUFFICIENT")


class CertificateKept(ConfigError):
    """A quick check was about to replace the campaign record of the same config."""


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


def read_record(path: str | Path) -> dict | None:
    """The record at ``path`` as a mapping (None: missing, unreadable or not a JSON object)."""
    try:
        record = json.loads(Path(path).read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        return None
    return record if isinstance(record, dict) else None


def write_verdict(
    config: PlatoonConfig,
    *,
    ok: bool,
    rate_hz: float,
    margins: Sequence[float],
    seeds: Sequence[int],
    evidence: str,
    path: str | Path | None = None,
    kind: str = "check",
    purpose: str = "vehicle",
    verdict: str | None = None,
    campaigns: Sequence[Mapping] = (),
) -> Path:
    """Write the record of a verdict on ``config`` (default beside ``config.source``).

    ``verdict`` (OK, NO, INSUFFICIENT) defaults to OK or NO from ``ok``; ``ok`` is True only
    with OK. ``campaigns``: what each campaign of a ``campaign`` record found (its scenario space
    included). Raises :class:`CertificateKept` instead of replacing a campaign record of this
    config with a ``check`` record.
    """
    if kind not in KINDS:
        raise ValueError(f"kind must be one of {KINDS}, got {kind!r}")
    if purpose not in PURPOSES:
        raise ValueError(f"purpose must be one of {PURPOSES}, got {purpose!r}")
    verdict = verdict or ("OK" if ok else "NO")
    if verdict not in VERDICTS:
        raise ValueError(f"verdict must be one of {VERDICTS}, got {verdict!r}")
    target = Path(path) if path is not None else record_path(config.source)
    digest = config_digest(config)
    existing = read_record(target)
    if (
        kind == "check"
        and existing is not None
        and existing.get("kind") == "campaign"
        and existing.get("digest") == digest
    ):
        raise CertificateKept(
            f"{target}: holds the campaign certificate of this config "
            f"({existing.get('verdict')}: {existing.get('evidence')}); a quick check does not "
            "replace it (re-run the campaign, or remove the record first)"
        )
    record = {
        "format": FORMAT,
        "config": Path(config.source).name,
        "digest": digest,
        "ok": bool(ok) and verdict == "OK",
        "verdict": verdict,
        "kind": kind,
        "purpose": purpose,
        "rate_hz": float(rate_hz),
        "margins": _finite(margins),
        "seeds": [int(s) for s in seeds],
        "evidence": evidence,
        "campaigns": [dict(c) for c in campaigns],
        "library": _version(),
        "written": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    temporary = target.with_name(target.name + ".tmp")
    temporary.write_text(json.dumps(record, indent=2, default=_plain) + "\n", encoding="utf-8")
    temporary.replace(target)  # atomic: a reader never sees half a record
    return target


def _plain(value):
    """JSON for what a campaign's scenario space may hold besides plain data (inf, tuples)."""
    if isinstance(value, (set, tuple)):
        return list(value)
    return str(value)


def verify_verdict(
    config: PlatoonConfig, path: str | Path | None = None, *, require_campaign: bool = False
) -> Verdict:
    """Is there an OK record for exactly this config (content and rate) and library version,
    for a vehicle (not research)? ``require_campaign``: a campaign certificate, not a check."""
    target = Path(path) if path is not None else record_path(config.source)
    remedy = (
        f"run `ppc campaign {config.source} --campaign FILE --verdict` (or the quick `ppc check "
        f"{config.source}`), which writes {target.name}"
    )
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
    kind = record.get("kind", "check")
    if record.get("purpose", "vehicle") != "vehicle":
        return Verdict(
            False,
            f"{target.name}: a research config ({evidence}), not for a vehicle: copy it and "
            "certify your own (`ppc config copy`, `ppc campaign ... --verdict`)",
        )
    if record.get("verdict") == "INSUFFICIENT":
        return Verdict(
            False, f"{target.name}: not enough runs for the campaign's target ({evidence})"
        )
    if record.get("ok") is not True:
        return Verdict(False, f"{target.name}: the verdict is NO ({evidence})")
    if kind != "campaign":
        if require_campaign:
            return Verdict(
                False, f"{target.name}: a quick check ({evidence}), no campaign certificate"
            )
        evidence += "; a quick check, no campaign certificate"
    return Verdict(True, f"{target.name}: OK at {rate:g} Hz ({evidence}, {record.get('written')})")
