#!/usr/bin/env bash
# run.sh - run ONE command on arm64: in a Debian arm64 root file system, with
# an aarch64 Python venv (/opt/venv) that has the project's dependencies, the
# checkout bind-mounted at its own path, under qemu-user emulation (TCG).
#
#   bash hil_tests/arm64/run.sh [--timeout SECONDS] [--] COMMAND [ARGS...]
#
# COMMAND runs in the caller's directory (which must be inside the checkout,
# else the checkout's top), with PATH starting at /opt/venv/bin, and is
# exec'ed with its arguments verbatim; for shell syntax use: run.sh -- sh -c '...'
# Exit status: COMMAND's own; 124 timeout; 125 setup or sandbox failure.
# See README.md for what it runs, how long it takes and the PPC_ARM64_* knobs.
set -euo pipefail

HERE=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd -P)
REPO=$(cd "$HERE/../.." && pwd -P)
export PPC_ARM64_CACHE=${PPC_ARM64_CACHE:-${HOME:-/root}/.cache/ppc-embedded/arm64}
QEMU=/usr/bin/qemu-aarch64-static

msg() { printf 'arm64: %s\n' "$*" >&2; }
die() { printf 'arm64: ERROR: %s\n' "$1" >&2; exit "${2:-125}"; }

TIMEOUT=${PPC_ARM64_TIMEOUT:-1200}
while [[ $# -gt 0 ]]; do
    case $1 in
        --timeout)   [[ $# -ge 2 ]] || die "--timeout needs a value" 2; TIMEOUT=$2; shift 2 ;;
        --timeout=*) TIMEOUT=${1#*=}; shift ;;
        -h|--help)   sed -n '2,12s/^# \{0,1\}//p' "${BASH_SOURCE[0]}"; exit 0 ;;
        --)          shift; break ;;
        -*)          die "unknown option $1 (use -- before the command)" 2 ;;
        *)           break ;;
    esac
done
[[ $# -gt 0 ]] || die "no command (run.sh -- COMMAND [ARGS...])" 2
[[ $TIMEOUT =~ ^[0-9]+$ && $TIMEOUT -gt 0 ]] || die "bad --timeout '$TIMEOUT'" 2

bash "$HERE/setup.sh" || die "setup failed (see above)"
# shellcheck disable=SC1091
source "$PPC_ARM64_CACHE/arm64.env"
R=$ARM64_ROOTFS
SITE="$R/opt/venv/lib/$ARM64_PYTHON/site-packages"

# the editable install: the checkout on the venv's path (run.sh binds it there)
printf '%s\n' "$REPO" >"$SITE/_ppc_embedded_checkout.pth"

WORKDIR=$PWD
[[ $WORKDIR == "$REPO" || $WORKDIR == "$REPO"/* ]] || WORKDIR=$REPO

# A clean environment, like hil_tests/vcan_vm/run.sh's.
ENVV=(PATH=/opt/venv/bin:/usr/local/bin:/usr/bin:/bin HOME=/root LANG=C.UTF-8
    VIRTUAL_ENV=/opt/venv "TERM=$([[ -t 1 ]] && echo "${TERM:-dumb}" || echo dumb)")
while IFS= read -r n; do
    [[ -n ${!n+x} ]] && ENVV+=("$n=${!n}")
done < <(printf '%s\n' USER LOGNAME TZ CI PYTHONDONTWRITEBYTECODE PYTHONUNBUFFERED \
    PYTHONHASHSEED PYTHONWARNINGS PYTHONFAULTHANDLER PYTHONIOENCODING PYTEST_ADDOPTS \
    NO_COLOR FORCE_COLOR PY_COLORS ${PPC_ARM64_PASS_ENV:-}; compgen -e | grep '^PPC_' || true)

binfmt_ok() {
    grep -qx enabled /proc/sys/fs/binfmt_misc/qemu-aarch64 2>/dev/null \
        && grep -q '^flags:.*F' /proc/sys/fs/binfmt_misc/qemu-aarch64
}

set +e
if [[ $(id -u) == 0 ]] && binfmt_ok && [[ ${PPC_ARM64_PROOT:-0} != 1 ]]; then
    # Private mount and PID namespaces: the mounts vanish with the command and
    # no process it started outlives it (the kernel kills the namespace).
    # shellcheck disable=SC2016  # the inner script expands its own arguments
    timeout -k 10 "$TIMEOUT" unshare --mount --pid --fork --kill-child --propagation private \
        bash -c '
        set -e
        R=$1 REPO=$2 WORKDIR=$3; shift 3
        mkdir -p "$R/proc" "$R/sys" "$R/dev" "$R/tmp" "$R/root"
        mount -t proc proc "$R/proc"
        mount --bind /sys "$R/sys"
        mount --bind /dev "$R/dev"
        mount -t tmpfs -o mode=1777 tmpfs "$R/dev/shm"
        mount -t devpts -o newinstance,ptmxmode=0666 devpts "$R/dev/pts"   # os.openpty()
        mount --bind "$R/dev/pts/ptmx" "$R/dev/ptmx"
        mount -t tmpfs -o mode=1777 tmpfs "$R/tmp"
        mkdir -p "$R$REPO"   # after /tmp: the checkout may live there
        mount --bind "$REPO" "$R$REPO"
        set +e
        chroot "$R" /usr/bin/env -C "$WORKDIR" -i "$@" </dev/null
        ' arm64 "$R" "$REPO" "$WORKDIR" "${ENVV[@]}" "$@"
    rc=$?
else
    command -v proot >/dev/null 2>&1 || die "neither binfmt_misc (as root) nor proot is available"
    timeout -k 10 "$TIMEOUT" proot -q "$QEMU" -r "$R" -b /dev -b /proc -b /sys -b "$REPO" \
        -w "$WORKDIR" /usr/bin/env -i "${ENVV[@]}" "$@" </dev/null
    rc=$?
fi
set -e
[[ $rc == 124 ]] && die "timed out after ${TIMEOUT}s (command killed)" 124
exit "$rc"
