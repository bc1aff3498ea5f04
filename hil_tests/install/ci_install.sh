#!/usr/bin/env bash
# CI: the wheel, installed outside the checkout with ONE bus extra, runs a platoon.
#
#   bash hil_tests/install/ci_install.sh [PYTHON]
#
# 1. builds the wheel from a copy of the checkout's files (pip wheel, build isolation);
# 2. installs it into fresh venvs in a temporary directory: `[can]` and `[mavlink]` for the
#    nodes (asserted: no numpy there), `[can,mavlink,sim]` for the plants (they simulate the
#    vehicles with numpy);
# 3. from an empty directory: `ppc config copy` a shipped config (with its verdict record), then
#    `ppc plant can` + two `ppc node can` over udp_multicast on loopback (real time), and
#    `ppc plant mavlink` (emulated ArduPilot rovers) + one `ppc node mavlink` per rover (the
#    emulated leader waits until every rover is armed in GUIDED) on loopback UDP; asserts on the
#    plants' state CSVs that the followers engaged and were commanded.
# pip downloads the dependencies from PyPI. Everything started is stopped on exit.
set -euo pipefail
PYTHON="${1:-python3}"
ROOT="$(cd "$(dirname "$0")/../.." && pwd)"
WORK="$(mktemp -d "${TMPDIR:-/tmp}/ppc-install.XXXXXX")"
PIDS=()
cleanup() {
    for pid in "${PIDS[@]}"; do kill "$pid" 2>/dev/null || true; done
    for pid in "${PIDS[@]}"; do wait "$pid" 2>/dev/null || true; done
    rm -rf "$WORK"
}
trap cleanup EXIT
step() { echo "[install ${SECONDS}s] $*"; }

step "wheel"
mkdir -p "$WORK/src" "$WORK/dist" "$WORK/run"
(cd "$ROOT" && git ls-files -z --cached --others --exclude-standard \
    | xargs -0 -I{} sh -c 'test -e "{}" && printf "%s\0" "{}"' \
    | tar --null -T - -cf -) | tar -xf - -C "$WORK/src"
"$PYTHON" -m pip wheel --quiet --no-deps --wheel-dir "$WORK/dist" "$WORK/src"
WHEEL="$(ls "$WORK"/dist/ppc_embedded-*.whl)"
"$PYTHON" -m zipfile -l "$WHEEL" >"$WORK/wheel.txt"
grep -q "ppc_embedded/shipped/platoon.dbc" "$WORK/wheel.txt"
grep -q "ppc_embedded/shipped/baselines/tuned_100hz.yaml" "$WORK/wheel.txt"  # compare --baseline-gains tuned
grep -q "ppc_embedded/shipped/campaigns/pf_100hz_evidence.yaml" "$WORK/wheel.txt"

for extras in can mavlink can,mavlink,sim; do
    step "venv [$extras]"
    "$PYTHON" -m venv "$WORK/venv-$extras"
    "$WORK/venv-$extras/bin/python" -m pip install --quiet "$WHEEL[$extras]"
done
CAN="$WORK/venv-can/bin"
MAV="$WORK/venv-mavlink/bin"
PLANT="$WORK/venv-can,mavlink,sim/bin"
for bin in "$CAN" "$MAV"; do
    if "$bin/python" -c "import numpy" 2>/dev/null; then
        echo "FAIL: numpy is installed in $(dirname "$bin") (a bus extra must not pull it)"; exit 1
    fi
done

cd "$WORK/run"  # no checkout here: configs and DBC come from the package
"$CAN/ppc" --version
"$CAN/ppc" config copy ir_robots_50hz robots.yaml
"$CAN/ppc" config list >configs.txt
grep -q "^ir_robots_50hz.yaml .* OK" configs.txt

step "CAN: plant + 2 nodes over udp_multicast on loopback, real time"
PORT="$("$PLANT/python" -c 'import socket; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
BUS=(--interface udp_multicast --channel 239.74.163.2 --bus-arg "port=$PORT")
for i in 1 2; do
    "$CAN/ppc" node can --config robots.yaml --vehicle "$i" "${BUS[@]}" 2>"node-can-$i.log" &
    PIDS+=($!)
done
"$PLANT/ppc" plant can --config robots.yaml "${BUS[@]}" --duration 6 --start-delay 2 \
    --states can-states.csv 2>plant-can.log
for pid in "${PIDS[@]}"; do kill -TERM "$pid"; done
for pid in "${PIDS[@]}"; do
    wait "$pid" || { echo "FAIL: a CAN node exited $?"; cat node-can-*.log; exit 1; }
done
PIDS=()
"$PLANT/python" - can-states.csv <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
assert len(rows) > 100, f"only {len(rows)} plant ticks recorded"
for i in (1, 2):
    engaged = [r for r in rows if r[f"state{i}"] == "2"]  # NodeState.ENGAGED
    commanded = [r for r in engaged if float(r[f"u{i}"]) != 0.0]
    assert engaged and commanded, f"node {i}: engaged {len(engaged)}, commanded {len(commanded)}"
    print(f"CAN node {i}: engaged on {len(engaged)} of {len(rows)} ticks, "
          f"max |u| {max(abs(float(r[f'u{i}'])) for r in commanded):.3g}")
PY

step "MAVLink: emulated ArduPilot rovers + a node per rover on loopback UDP"
# rovers ready at once (no EKF start-up), streams at the config's 50 Hz
"$PLANT/ppc" plant mavlink --config robots.yaml --port-base 0 --clock realtime --duration 10 \
    --init-time 0 --position-time 0 --min-interval 0.02 --leader-delay 1 \
    --csv mavlink-states.csv >plant-mavlink.out 2>plant-mavlink.log &
PIDS+=($!)
for _ in $(seq 100); do  # the plant prints one line per rover once it listens (<= 10 s)
    [ "$(grep -c -- '--url' plant-mavlink.out || true)" -ge 4 ] && break
    sleep 0.1
done
NODES=()
for i in 1 2 3 4; do  # config/ir_robots_50hz.yaml: 4 followers
    url="$(sed -n "s/^rover $i: .*--url \(udpout:127\.0\.0\.1:[0-9]*\).*/\1/p" plant-mavlink.out)"
    [ -n "$url" ] || { echo "FAIL: no URL for rover $i"; cat plant-mavlink.out plant-mavlink.log; exit 1; }
    "$MAV/ppc" node mavlink --config robots.yaml --vehicle "$i" --url "$url" --arm \
        --set-mode GUIDED --duration 8 2>"node-mavlink-$i.log" &
    NODES+=($!)
    PIDS+=($!)
done
for pid in "${NODES[@]}"; do
    wait "$pid" || { echo "FAIL: a MAVLink node exited $?"; cat node-mavlink-*.log; exit 1; }
done
wait "${PIDS[0]}" || { echo "FAIL: the MAVLink plant exited $?"; cat plant-mavlink.log; exit 1; }
PIDS=()
for i in 1 2 3 4; do grep -q "PPC$i: engaged" "node-mavlink-$i.log"; done
"$PLANT/python" - mavlink-states.csv <<'PY'
import csv, sys
rows = list(csv.DictReader(open(sys.argv[1])))
assert len(rows) > 100, f"only {len(rows)} plant rows recorded"
for i in (1, 2, 3, 4):
    top = max(abs(float(r[f"v{i}"])) for r in rows)
    assert top > 0.05, f"rover {i} never moved (max |v| {top:.3g} m/s)"
    print(f"MAVLink rover {i}: max |v| {top:.3g} m/s over {len(rows)} rows")
PY
step "OK"
