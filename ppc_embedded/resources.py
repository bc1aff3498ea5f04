"""The files shipped inside the package: the example configs, their verdict records, the DBC.

They are package data (``ppc_embedded/shipped/``, which in a checkout is a symbolic link to the
repository's ``config/``), found with :mod:`importlib.resources` from any working directory,
whether the package runs from a checkout or from an installed wheel.
"""

from __future__ import annotations

import argparse
import shutil
from importlib.resources import files
from pathlib import Path

from ppc_embedded.config import ConfigError, load_config
from ppc_embedded.verdict import read_record, record_path, verify_verdict

__all__ = ["add_arguments", "copy_config", "describe", "run", "shipped_configs", "shipped_path"]


def shipped_path(name: str) -> Path:
    """The shipped file ``name`` (e.g. ``platoon.dbc``) as a file-system path."""
    return Path(str(files("ppc_embedded") / "shipped" / name))


def shipped_configs() -> list[str]:
    """Names of the shipped platoon configs (``paper_pf.yaml``, ...), sorted."""
    return sorted(path.name for path in shipped_path(".").glob("*.yaml"))


def copy_config(name: str, destination: str | Path) -> list[Path]:
    """Copy shipped config ``name`` (with or without ``.yaml``), its verdict record and the shipped
    files it names (a leader profile CSV).

    ``destination`` is a directory or a ``.yaml`` file name; existing files are not overwritten.
    Returns the files written. The record still matches the copy: it depends on the content only.
    """
    file = name if name.endswith(".yaml") else f"{name}.yaml"
    if file not in shipped_configs():
        raise ConfigError(
            f"{name}: no such shipped config (shipped: {', '.join(shipped_configs())})"
        )
    source = shipped_path(file)
    target = Path(destination)
    target = target / file if target.is_dir() else target
    if target.suffix != ".yaml":
        raise ConfigError(f"{destination}: the copy must be a directory or a .yaml file name")
    pairs = [(source, target)]
    if record_path(source).exists():
        pairs.append((record_path(source), record_path(target)))
    for companion in _companions(load_config(source).raw):
        pairs.append((shipped_path(companion), target.with_name(companion)))
    for _, written in pairs:
        if written.exists():
            raise ConfigError(f"{written}: exists already (not overwritten)")
    for original, written in pairs:
        shutil.copyfile(original, written)
    return [written for _, written in pairs]


def _companions(value: object) -> list[str]:
    """Shipped files a config names by a relative path (e.g. a leader profile CSV)."""
    if isinstance(value, dict):
        return [name for item in value.values() for name in _companions(item)]
    if isinstance(value, list):
        return [name for item in value for name in _companions(item)]
    if isinstance(value, str) and "/" not in value and not value.endswith(".yaml"):
        return [value] if shipped_path(value).is_file() else []
    return []


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """``ppc config list`` and ``ppc config copy NAME DEST``."""
    actions = parser.add_subparsers(dest="action", required=True)
    actions.add_parser(
        "list", help="the shipped configs, their rates, verdicts and certifying campaigns"
    )
    copy = actions.add_parser("copy", help="copy a shipped config and its verdict record")
    copy.add_argument("name", help="a name from `ppc config list` (.yaml optional)")
    copy.add_argument("destination", help="a directory or a .yaml file name")


def run(args: argparse.Namespace) -> int:
    if args.action == "copy":
        for path in copy_config(args.name, args.destination):
            print(path)
        return 0
    for name in shipped_configs():
        print(describe(name))
    return 0


def describe(name: str) -> str:
    """``ppc config list``'s entry of a shipped config: one line (rate, OK or NO, the node's
    reason), then for a campaign certificate one indented line per campaign (its runs, bound,
    target and scenario space)."""
    path = shipped_path(name)
    config = load_config(path)
    verdict = verify_verdict(config)
    record = read_record(record_path(path)) or {}
    kind = "research" if record.get("purpose") == "research" else record.get("kind", "check")
    kind = kind if record else "-"
    state = "OK  " if verdict.ok else "NO  "
    lines = [f"{name:26s} {config.rate_hz:7g} Hz  {state}{kind:9s} {verdict.message}"]
    for campaign in record.get("campaigns") or []:
        if isinstance(campaign, dict):
            lines.append(f"{'':28s}{campaign.get('summary', '?')}")
    return "\n".join(lines)
