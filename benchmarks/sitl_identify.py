"""``ppc identify`` on real ArduPilot Rover SITL: the live step test started while the autopilot
powers up (it must survive the start-up's mode reverts), then the fit of its telemetry log
against the fit of the autopilot's own DataFlash log of the same run.

    PYTHONPATH=. python benchmarks/sitl_identify.py [--keep tests/data/sitl]

Runs under the SITL lock (hil_tests/sitl/sitl_harness.py: one follower, the step test on the
node's port SERIAL1). ``--keep DIR`` writes the two logs, trimmed to what ``ppc identify`` reads
(``sitl-steps.tlog``, ``sitl-steps.bin``), for tests/test_identify.py.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "hil_tests" / "sitl"))

from sitl_harness import SitlPlatoon, find_sitl, sitl_lock  # noqa: E402

from ppc_embedded.sim.identify import identify, read_dataflash, read_tlog, step_test  # noqa: E402

TLOG_KEEP = {
    "HEARTBEAT",
    "ATTITUDE",
    "LOCAL_POSITION_NED",
    "SET_POSITION_TARGET_LOCAL_NED",
    "COMMAND_LONG",
    "COMMAND_ACK",
    "STATUSTEXT",
}
DATAFLASH_KEEP = {"FMT", "FMTU", "UNIT", "MULT", "MODE", "GUIP", "PIDA", "THR"}
DATAFLASH_HEAD = b"\xa3\x95"
FMT_TYPE = 128


def trim_tlog(source: Path, target: Path) -> None:
    """Only the messages a step test's fit reads (and its commands and texts)."""
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(source), dialect="ardupilotmega")
    with open(target, "wb") as out:
        while (msg := log.recv_msg()) is not None:
            if msg.get_type() in TLOG_KEEP:
                out.write(int(msg._timestamp * 1e6).to_bytes(8, "big") + msg.get_msgbuf())
    log.close()


def trim_dataflash(source: Path, target: Path) -> None:
    """The records of DATAFLASH_KEEP, byte for byte (a DataFlash record: A3 95, its type, its
    payload; the lengths come from the log's own FMT records)."""
    data = source.read_bytes()
    lengths, names = {FMT_TYPE: 89}, {FMT_TYPE: "FMT"}
    out, i = bytearray(), 0
    while i + 3 <= len(data):
        if data[i : i + 2] != DATAFLASH_HEAD or data[i + 2] not in lengths:
            i += 1  # resynchronise (a torn last block)
            continue
        kind, length = data[i + 2], lengths[data[i + 2]]
        record = data[i : i + length]
        if kind == FMT_TYPE and len(record) == length:
            lengths[record[3]] = record[4]
            names[record[3]] = record[5:9].rstrip(b"\0").decode("ascii", "replace")
        if names[kind] in DATAFLASH_KEEP and len(record) == length:
            out += record
        i += length
    target.write_bytes(bytes(out))


def fit(recording):
    (best,) = identify(recording, structures=("second-coast",), generations=40)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", type=Path, help="write the trimmed logs into this directory")
    args = parser.parse_args()
    binary = find_sitl()
    if binary is None:
        sys.exit("no ArduPilot SITL binary (ARDUPILOT_SITL or ../shared/ardupilot-sitl)")
    workdir = Path(tempfile.mkdtemp(prefix="ppc-identify-"))
    tlog = workdir / "identify.tlog"
    with sitl_lock():
        platoon = SitlPlatoon(binary, 1, workdir=workdir, keep=True)
        try:
            platoon.start()  # powers up now: the step test connects while it boots
            follower = platoon.vehicles[1]
            assert follower.wire is not None
            step_test(
                follower.wire.url,
                steps=(0.5, 1.0),
                hold=5.0,
                arm=True,
                max_speed=1.0,
                max_distance=30.0,
                target_system=follower.sysid,
                tlog=tlog,
            )
        finally:
            platoon.stop()
    dataflash = max((workdir / "vehicle1" / "logs").glob("*.BIN"), key=lambda p: p.stat().st_mtime)
    print(f"logs: {tlog} ({tlog.stat().st_size} B), {dataflash} ({dataflash.stat().st_size} B)")
    if args.keep:
        trim_tlog(tlog, args.keep / "sitl-steps.tlog")
        trim_dataflash(dataflash, args.keep / "sitl-steps.bin")
        tlog, dataflash = args.keep / "sitl-steps.tlog", args.keep / "sitl-steps.bin"
        print(f"kept: {tlog} ({tlog.stat().st_size} B), {dataflash} ({dataflash.stat().st_size} B)")
    for name, recording in (("tlog", read_tlog(tlog)), ("DataFlash", read_dataflash(dataflash))):
        best = fit(recording)
        print(f"{name:9s} {len(recording.t)} samples, RMS {best.rms:.4f} m/s: {best.parameters()}")


if __name__ == "__main__":
    main()
