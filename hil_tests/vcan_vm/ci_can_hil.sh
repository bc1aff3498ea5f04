#!/bin/sh
# Run inside the VM (hil_tests/vcan_vm/run.sh): capture vcan0 with candump while the CAN HIL
# subset (-m vcan) runs on the real SocketCAN channel, then decode the capture with the DBC.
# --capture=sys: pytest's fd capture uses unlinked temporary files, which the 9p host share of
# the VM cannot truncate.
#   sh hil_tests/vcan_vm/ci_can_hil.sh PYTHON [PYTEST ARGS...]
set -u
python="$1"
shift
out="${PPC_VCAN_OUT:-out/vcan}"
mkdir -p "$out"
candump -L vcan0 > "$out/candump.log" &
dump=$!
sleep 0.5
"$python" -m pytest hil_tests/can -m vcan --can-interface socketcan --can-channel vcan0 \
    -p no:cacheprovider --capture=sys "$@"
rc=$?
sleep 0.5
kill "$dump"
wait "$dump" 2>/dev/null
[ "$rc" -eq 0 ] || exit "$rc"
exec "$python" hil_tests/can/decode_capture.py --expect-fault-flags "$out/candump.log"
