#!/bin/sh
# Run on arm64 (inside hil_tests/arm64/run.sh): the unit tests, then the CAN HIL subset
# (-m vcan) over python-can's virtual interface (qemu-user has no SocketCAN of its own).
# Prints the machine and Python first, so the log shows that it really ran on aarch64.
#   sh hil_tests/arm64/ci.sh [PYTEST ARGS...]      (e.g. -q, -x, --durations=20)
set -u
# Hypothesis without its 200 ms per-example deadline: emulated code is many times slower
# and a loaded host stalls single examples (a timing check, not a property of the code)
export PYTHONPATH="$(cd "$(dirname "$0")" && pwd)${PYTHONPATH:+:$PYTHONPATH}"
# CI=1 makes a test fail, not skip, when a CI tool is missing (systemd-analyze); the x86_64 run
# has them, this root fs has not, so here such tests skip
unset CI
python -c 'import platform, sys; print("arm64:", platform.machine(), platform.platform(), "Python", sys.version.split()[0])'
[ "$(uname -m)" = aarch64 ] || { echo "arm64: not running on aarch64" >&2; exit 125; }
python -m pytest tests -p hypothesis_no_deadline -p no:cacheprovider "$@"
unit=$?
python -m pytest hil_tests/can -m vcan -p hypothesis_no_deadline -p no:cacheprovider "$@"
hil=$?
[ "$unit" -eq 0 ] || exit "$unit"
exit "$hil"
