#!/usr/bin/env python3
"""Set-up and the two everyday commands, with nothing but Python 3.10+ and pip.

    python3 tasks.py demo   # venv + install, then simulate config/paper_pf.yaml (summary, plots)
    python3 tasks.py test   # venv + install, then the whole test suite: unit + HIL, then SITL

``test`` runs everything but the real-autopilot tests first, then ``sitl`` (``hil_tests/sitl``,
real ArduPilot Rover SITL in real time, about 7 min) on its own, so that nothing else takes the
CPU it needs; it fails if either part fails. Given test paths (``tasks.py test tests/x.py``) it
runs just those.

Other targets: ``lint`` (ruff), ``bench`` (benchmarks), ``verdicts`` (``ppc check`` every shipped
config and write its verdict record beside it, research or vehicle as campaigns/certify.yaml says; a
campaign certificate is kept: ``ppc campaign --certify`` rewrites those), ``install`` (build the
wheel, install it with one bus extra into fresh venvs outside the checkout, run a plant and nodes
from there), ``vcan`` (CAN HIL tests on a real SocketCAN vcan0 inside a throwaway QEMU VM; needs
root for apt), ``arm64`` (the vehicle-side unit tests and the CAN HIL subset on aarch64: a Debian
arm64 root fs under qemu-user), ``sitl`` (``hil_tests/sitl``: the node on real ArduPilot Rover SITL,
from ``$ARDUPILOT_SITL`` or ``../shared/ardupilot-sitl/``; real time, so one SITL run at a time: the
tests take ``flock /tmp/ppc-sitl.lock`` themselves). The venv is ``.venv`` (or ``$PPC_VENV``); it is
(re)installed when pyproject.toml is newer than its stamp.
"""

from __future__ import annotations

import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = Path(os.environ.get("PPC_VENV", ROOT / ".venv"))
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PYTHON = BIN / "python"
STAMP = VENV / ".ppc-installed"
SITL = (PYTHON, "-m", "pytest", "-m", "sitl", "hil_tests/sitl", "--durations=0")


def ensure_venv() -> None:
    pyproject = ROOT / "pyproject.toml"
    if STAMP.exists() and STAMP.stat().st_mtime >= pyproject.stat().st_mtime:
        return
    if not PYTHON.exists():
        print(f"creating {VENV}", flush=True)
        venv.create(VENV, with_pip=True)
    run(PYTHON, "-m", "pip", "install", "--quiet", "--upgrade", "pip")
    run(PYTHON, "-m", "pip", "install", "--quiet", "-e", f"{ROOT}[all,dev]")
    STAMP.touch()


RECORD_VERDICTS = """
import sys
from pathlib import Path
from ppc_embedded import load_config
from ppc_embedded.sim.campaign import certification
from ppc_embedded.sim.check import check_config
from ppc_embedded.verdict import CertificateKept, write_verdict
purposes = {name: entry["purpose"] for name, entry in certification().items()}
for path in sys.argv[1:]:
    config = load_config(path)
    report = check_config(config, jobs=2)
    runs = report.simulated
    margins, seeds = [r["margin"] for r in runs], [r["seed"] for r in runs]
    evidence = f"ppc check, {len(runs)} seeds"
    try:  # the purpose (vehicle or research) is the manifest's, campaigns/certify.yaml
        record = write_verdict(
            config, ok=report.ok, rate_hz=config.rate_hz, margins=margins, seeds=seeds,
            evidence=evidence, purpose=purposes.get(Path(path).name, "vehicle"),
        )
    except CertificateKept as exc:
        record = f"kept ({exc})"
    print(f"{path}: {'OK' if report.ok else 'NO'} -> {record}", flush=True)
"""


def run(*command: object) -> None:
    result = subprocess.run([str(c) for c in command], cwd=ROOT)
    if result.returncode:
        sys.exit(result.returncode)


def main(argv: list[str]) -> None:
    target, rest = (argv[0], argv[1:]) if argv else ("test", [])
    ensure_venv()
    if target == "demo":
        run(BIN / "ppc", "simulate", "config/paper_pf.yaml", "--out", "out/demo", *rest)
    elif target == "test":
        suite = subprocess.run([str(PYTHON), "-m", "pytest", "-m", "not sitl", *rest], cwd=ROOT)
        if not any((ROOT / arg.split("::")[0]).exists() for arg in rest if arg[:1] != "-"):
            run(*SITL, *rest)
        sys.exit(suite.returncode)
    elif target == "sitl":
        run(*SITL, *rest)
    elif target == "lint":
        run(BIN / "ruff", "check", ".")
        run(BIN / "ruff", "format", "--check", ".")
    elif target == "bench":
        for script in sorted((ROOT / "benchmarks").glob("*.py")):
            run(PYTHON, script, *rest)
    elif target == "verdicts":
        run(PYTHON, "-c", RECORD_VERDICTS, *(rest or sorted((ROOT / "config").glob("*.yaml"))))
    elif target == "install":
        run("bash", "hil_tests/install/ci_install.sh", PYTHON, *rest)
    elif target == "vcan":
        # a throwaway QEMU VM with a real SocketCAN vcan0: the CAN HIL subset runs on it while
        # candump captures the bus, then the capture is decoded with the DBC (an assertion)
        run(
            "bash",
            "hil_tests/vcan_vm/run.sh",
            "--timeout",
            "1500",
            "--",
            "sh",
            "hil_tests/vcan_vm/ci_can_hil.sh",
            PYTHON,
            "-q",
            *rest,
        )
    elif target == "arm64":
        # the vehicle-side unit tests and the CAN HIL subset (virtual bus) on aarch64: a Debian
        # arm64 root fs under qemu-user (binfmt_misc), aarch64 wheels (hil_tests/arm64/ci.sh)
        run(
            "bash",
            "hil_tests/arm64/run.sh",
            "--timeout",
            "2400",
            "--",
            "sh",
            "hil_tests/arm64/ci.sh",
            "-q",
            *rest,
        )
    else:
        targets = "demo, test, sitl, lint, bench, verdicts, install, vcan or arm64"
        sys.exit(f"unknown target {target!r}: use {targets}")


if __name__ == "__main__":
    main(sys.argv[1:])
