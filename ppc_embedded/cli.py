"""The ``ppc`` command: simulate, compare, check, tune, and the bus nodes and plants.

This is the outermost layer: it may import everything. Bus backends are imported only when
their subcommand runs, so ``ppc simulate`` works without the CAN or MAVLink extras.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from ppc_embedded import __version__

# subcommand group -> backend -> module providing add_arguments(parser) and run(args) -> int
BUS_COMMANDS = {
    "node": {"can": "bridges.can.node", "mavlink": "bridges.mavlink.node_cli"},
    "plant": {"can": "bridges.can.plant", "mavlink": "bridges.mavlink.plant"},
}
# top-level subcommand -> module providing add_arguments(parser) and run(args) -> int
COMMANDS = {
    "simulate": (
        "ppc_embedded.sim.cli_simulate",
        "simulate a platoon and plot the paper's figures",
    ),
    "compare": ("ppc_embedded.sim.compare", "E_ts / E_ss vs N: PPC-PF, PPC-BD, linear baselines"),
    "check": ("ppc_embedded.sim.check", "is a config implementable at its tick rate?"),
    "tune": ("ppc_embedded.sim.tune", "find gains that keep the funnels at a given tick rate"),
    "plot": ("ppc_embedded.sim.cli_plot", "summary and figures of a recorded run (sim or bus)"),
    "identify": (
        "ppc_embedded.sim.identify",
        "fit a vehicle response model from a log or a live step test",
    ),
    "campaign": ("ppc_embedded.sim.campaign", "certify a config over many scenarios, on Dask"),
    "config": ("ppc_embedded.resources", "list the shipped configs, copy one (with its verdict)"),
    "service": ("bridges.service", "a systemd unit for one node (Type=notify, watchdog)"),
}


# third-party module -> the extra that installs it
EXTRAS = {
    "numpy": "sim",
    "scipy": "sim",
    "matplotlib": "sim",
    "can": "can",
    "cantools": "can",
    "msgpack": "can",
    "pymavlink": "mavlink",
    "dask": "campaign",
    "distributed": "campaign",
    "pyarrow": "campaign",
}


def missing_extra(exc: ImportError) -> str | None:
    """One line naming the extra that provides the module ``exc`` misses, or None."""
    root = (exc.name or "").split(".")[0]
    extra = EXTRAS.get(root)
    if extra is None:
        return None
    return f"{root} is not installed: pip install 'ppc-embedded[{extra}]'"


def _load(module_name: str):
    try:
        return importlib.import_module(module_name)
    except ImportError as exc:
        return exc


def build_parser(argv: Sequence[str] = ()) -> argparse.ArgumentParser:
    """The parser; only the module of the subcommand named in ``argv`` is imported."""
    words = [a for a in argv if not a.startswith("-")]
    chosen = words[:2]
    parser = argparse.ArgumentParser(prog="ppc", description=__doc__.splitlines()[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    commands = parser.add_subparsers(dest="command", required=True)
    for name, (module_name, help_text) in COMMANDS.items():
        sub = commands.add_parser(name, help=help_text)
        if chosen[:1] == [name]:
            _attach(sub, module_name)
    for group, backends in BUS_COMMANDS.items():
        sub = commands.add_parser(group, help=f"run a {group} on a bus ({', '.join(backends)})")
        kinds = sub.add_subparsers(dest="backend", required=True)
        for backend, module_name in backends.items():
            kind = kinds.add_parser(backend, help=f"{backend} {group}")
            if chosen == [group, backend]:
                _attach(kind, module_name)
    return parser


def _attach(parser: argparse.ArgumentParser, module_name: str) -> None:
    module = _load(module_name)
    if isinstance(module, ImportError):
        parser.set_defaults(_missing=missing_extra(module) or f"{module_name}: {module}")
        return
    module.add_arguments(parser)
    parser.set_defaults(_run=module.run)


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(argv)
    args, unknown = parser.parse_known_args(argv)
    missing = getattr(args, "_missing", None)
    if missing:
        print(f"ppc: {missing}", file=sys.stderr)
        return 2
    if unknown:
        parser.error(f"unrecognized arguments: {' '.join(unknown)}")
    from ppc_embedded.config import ConfigError

    try:
        return int(args._run(args) or 0)
    except ConfigError as exc:
        print(f"ppc: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:  # an optional dependency imported where it is needed
        hint = missing_extra(exc)
        if hint is None:
            raise
        print(f"ppc: {hint}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
