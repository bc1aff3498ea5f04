#!/bin/sh
# Run inside the VM (hil_tests/vcan_vm/run.sh): capture vcan0 with candump while the CAN HIL
# subset (-m vcan) runs on the real SocketCAN channel, then decode the capture with the DBC.
# Output capture is off (-s): pytest's fd capture breaks on the VM's 9p share of the host
# (ENOENT on an unlinked temporary file, seen after the fault tests); temporary files go to
# the guest's own tmpfs (/dev/shm) for the same reason.
#   sh hil_tests/vcan_vm/ci_can_hil.sh PYTHON [PYTEST ARGS...]
set -u
if [ -d /dev/shm ] && [ -w /dev/shm ]; then
    export TMPDIR=/dev/shm
fi
python="$1"
shift
out="${PPC_VCAN_OUT:-out/vcan}"
mkdir -p "$out"
candump -L vcan0 > "$out/candump.log" &
dump=$!
sleep 0.5
"$python" -m pytest hil_tests/can -m vcan --can-interface socketcan --can-channel vcan0 \
    -p no:cacheprovider -s "$@"
rc=$?
sleep 0.5
kill "$dump"
wait "$dump" 2>/dev/null
[ "$rc" -eq 0 ] || exit "$rc"
exec "$python" hil_tests/can/decode_capture.py --expect-fault-flags --expect-v2v "$out/candump.log"
