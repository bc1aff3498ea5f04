#!/bin/sh
# Run on arm64 (inside hil_tests/arm64/run.sh): the vehicle-side unit tests, then the CAN HIL subset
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
# What runs on the vehicle's computer (docs/architecture.md): the controller and its stages, the
# law, configs and verdict records, the CAN and MAVLink codecs and nodes, the runtime and the
# service units. The desktop tools (simulator, check/tune/compare/campaign, identify, the SITL
# model) run on x86_64 in `tasks.py test`; under qemu-user their numerics took 30+ min alone.
VEHICLE_TESTS="tests/test_allocation.py tests/test_can_codec.py tests/test_config.py
  tests/test_controller.py tests/test_law.py tests/test_layering.py tests/test_mavlink_node.py
  tests/test_mavlink_protocol.py tests/test_mavlink_transports.py tests/test_properties.py
  tests/test_resources.py tests/test_runtime.py tests/test_service.py tests/test_stages.py
  tests/test_verdict.py"
# shellcheck disable=SC2086
python -m pytest $VEHICLE_TESTS -p hypothesis_no_deadline -p no:cacheprovider "$@"
unit=$?
python -m pytest hil_tests/can -m vcan -p hypothesis_no_deadline -p no:cacheprovider "$@"
hil=$?
[ "$unit" -eq 0 ] || exit "$unit"
exit "$hil"
