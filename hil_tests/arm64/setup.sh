#!/usr/bin/env bash
# setup.sh - prepare the arm64 (aarch64) Debian root file system that
# hil_tests/arm64/run.sh runs commands in, under qemu-user emulation.
#
#   * installs the host tools that are missing (apt-get, as root):
#       qemu-user-static (the emulator), mmdebstrap + arch-test (the root fs)
#   * registers qemu-aarch64-static with binfmt_misc (flag F: the kernel keeps
#     the emulator open, so it also works inside the chroot); mounts
#     binfmt_misc first if needed.  Without binfmt_misc, run.sh uses proot.
#   * builds the root fs from Debian's arm64 packages with
#     `mmdebstrap --variant=extract` (python3 and its libraries, dash,
#     coreutils: unpacked, no maintainer script runs under emulation) and
#     byte-compiles its standard library with the host's python3.11 when it is
#     the same minor version (.pyc files do not depend on the CPU)
#   * makes a venv in the root fs (/opt/venv) and fills it from PyPI's aarch64
#     wheels with the HOST's pip (`pip download/install --platform ...
#     --only-binary=:all: --target`): no pip runs under emulation.  The
#     requirements are the project's own (pyproject.toml: dependencies + the
#     extras in PPC_ARM64_EXTRAS, ruff left out).  The project itself is
#     installed like `pip install -e`: its dist-info plus a .pth file that
#     run.sh points at the checkout (bind-mounted at the same path).
#
# Everything lands in ${PPC_ARM64_CACHE:-$HOME/.cache/ppc-embedded/arm64}.
# Idempotent: with the cache complete (and this file and pyproject.toml
# unchanged) a run only checks a stamp.  A changed pyproject.toml rebuilds the
# venv only (the root fs and the downloaded wheels stay).
#
# Knobs: PPC_ARM64_CACHE, PPC_ARM64_SUITE (bookworm), PPC_ARM64_MIRROR,
#        PPC_ARM64_EXTRAS (sim,can,mavlink,dev), PPC_ARM64_HOST_PYTHON (a host
#        python with pip; default the project's .venv, else python3),
#        PPC_ARM64_FORCE_SETUP=1 (rebuild the venv and stamp).
set -euo pipefail

SELF=$(readlink -f "${BASH_SOURCE[0]}")
REPO=$(cd "$(dirname "$SELF")/../.." && pwd -P)
CACHE=${PPC_ARM64_CACHE:-${HOME:-/root}/.cache/ppc-embedded/arm64}
ROOTFS="$CACHE/rootfs"
WHEELS="$CACHE/wheels"
STAMP="$CACHE/arm64.env"
SUITE=${PPC_ARM64_SUITE:-bookworm}
MIRROR=${PPC_ARM64_MIRROR:-http://deb.debian.org/debian}
EXTRAS=${PPC_ARM64_EXTRAS:-sim,can,mavlink,dev}
# Debian packages of the root fs (their dependencies come along).
ROOTFS_PACKAGES=python3,libstdc++6,libgcc-s1,dash,coreutils
# Not needed to run the tests on arm64 (a linter).
SKIP_REQUIREMENTS=(ruff)
QEMU=/usr/bin/qemu-aarch64-static
BINFMT=/proc/sys/fs/binfmt_misc
export DEBIAN_FRONTEND=noninteractive LC_ALL=C

log() { printf 'arm64 setup: %s\n' "$*" >&2; }
die() { printf 'arm64 setup: ERROR: %s\n' "$*" >&2; exit 1; }

host_python() {
    local p=${PPC_ARM64_HOST_PYTHON:-}
    if [[ -z $p ]]; then
        p="${PPC_VENV:-$REPO/.venv}/bin/python"
        [[ -x $p ]] || p=python3
    fi
    "$p" -m pip --version >/dev/null 2>&1 || die "$p has no pip (set PPC_ARM64_HOST_PYTHON)"
    echo "$p"
}

key() {   # what the venv depends on
    cat "$SELF" "$REPO/pyproject.toml" | sha256sum | cut -d' ' -f1
}

binfmt_ready() {
    [[ -r $BINFMT/qemu-aarch64 ]] && grep -qx enabled "$BINFMT/qemu-aarch64" \
        && grep -q '^flags:.*F' "$BINFMT/qemu-aarch64"
}

cache_ready() {
    [[ ${PPC_ARM64_FORCE_SETUP:-0} != 1 && -r $STAMP && -x $QEMU ]] || return 1
    # shellcheck disable=SC1090
    (source "$STAMP" && [[ ${SETUP_KEY:-} == "$(key)" ]]) || return 1
    # as root, (re-)register binfmt_misc rather than fall back to the slower proot
    binfmt_ready || { [[ $(id -u) != 0 ]] && command -v proot >/dev/null 2>&1; }
}

# ---------------------------------------------------------------- fast path
cache_ready && exit 0

mkdir -p "$CACHE"
exec 9>"$CACHE/.lock"
flock 9 2>/dev/null || true   # serialise concurrent setups
cache_ready && exit 0

# ------------------------------------------------------------ host packages
APT_UPDATED=0
apt_install() {
    [[ $# -gt 0 ]] || return 0
    [[ $(id -u) == 0 ]] || die "missing host packages ($*); run this script as root once"
    if [[ $APT_UPDATED == 0 ]] && ! apt-get install -y -qq --no-install-recommends "$@" >&2; then
        log "apt-get update"
        apt-get update -qq >&2 || die "apt-get update failed"
        APT_UPDATED=1
    fi
    log "apt-get install $*"
    apt-get install -y -qq --no-install-recommends "$@" >&2 || die "apt-get install $* failed"
}
need=()
[[ -x $QEMU ]] || need+=(qemu-user-static)
command -v mmdebstrap >/dev/null 2>&1 || need+=(mmdebstrap)
command -v arch-test >/dev/null 2>&1 || need+=(arch-test)
apt_install "${need[@]}"

# ----------------------------------------------------------------- binfmt
register_binfmt() {
    local conf=/usr/lib/binfmt.d/qemu-aarch64.conf
    [[ -e $BINFMT/register ]] || mount -t binfmt_misc binfmt_misc "$BINFMT" 2>/dev/null || return 1
    if [[ -e $BINFMT/qemu-aarch64 ]] && ! binfmt_ready; then
        echo -1 >"$BINFMT/qemu-aarch64" 2>/dev/null || return 1   # re-register with F
    fi
    if [[ ! -e $BINFMT/qemu-aarch64 ]]; then
        [[ -r $conf ]] || return 1
        # Debian's entry, with the static emulator itself as interpreter and
        # flags O (pass the fd) C (credentials) F (fix binary: usable in chroots).
        sed -E 's#:[^:]*:[A-Z]*$#:'"$QEMU"':OCF#' "$conf" >"$BINFMT/register" 2>/dev/null || return 1
    fi
    binfmt_ready
}
if ! binfmt_ready; then
    if register_binfmt; then
        log "registered $QEMU for aarch64 ELF binaries (binfmt_misc, flags OCF)"
    else
        log "binfmt_misc unavailable: run.sh will use proot -q $QEMU"
        command -v proot >/dev/null 2>&1 || apt_install proot
    fi
fi

# ---------------------------------------------------------------- root fs
if [[ ! -r $ROOTFS/.ppc-complete ]]; then
    log "mmdebstrap $SUITE arm64 ($ROOTFS_PACKAGES), extract only"
    rm -rf "$ROOTFS.new"
    mmdebstrap --quiet --mode=root --arch=arm64 --variant=extract \
        --include="$ROOTFS_PACKAGES" "$SUITE" "$ROOTFS.new" "$MIRROR" >&2 \
        || die "mmdebstrap failed"
    PYV=$(basename "$(compgen -G "$ROOTFS.new/usr/bin/python3.[0-9]*" | grep -E 'python3\.[0-9]+$' | head -n 1)")
    [[ $PYV == python3.* ]] || die "no python3.X in the root fs"
    mkdir -p "$ROOTFS.new"/{opt,tmp,proc,sys,dev,root}
    chmod 1777 "$ROOTFS.new/tmp"
    # The standard library's .pyc (Debian's postinst would make them): with
    # the host's interpreter when it is the same minor version, else emulated.
    if command -v "$PYV" >/dev/null 2>&1; then
        "$PYV" -m compileall -q -j0 -s "$ROOTFS.new" -p / "$ROOTFS.new/usr/lib/$PYV" >/dev/null \
            || log "WARNING: compileall of the standard library reported errors"
    else
        log "no host $PYV: byte-compiling the standard library under emulation"
        chroot "$ROOTFS.new" "/usr/bin/$PYV" -m compileall -q "/usr/lib/$PYV" >/dev/null || true
    fi
    echo "$PYV" >"$ROOTFS.new/.ppc-complete"
    rm -rf "$ROOTFS"
    mv "$ROOTFS.new" "$ROOTFS"
fi
PYV=$(<"$ROOTFS/.ppc-complete")
PYVER=${PYV#python}            # e.g. 3.11
PYTAG=cp${PYVER/./}            # e.g. cp311
GLIBC=$(compgen -G "$ROOTFS/lib/aarch64-linux-gnu/libc.so.6" >/dev/null \
    && strings "$ROOTFS/lib/aarch64-linux-gnu/libc.so.6" | sed -n 's/^GLIBC_2\.\([0-9]*\)$/\1/p' | sort -n | tail -n 1)
[[ $GLIBC =~ ^[0-9]+$ ]] || GLIBC=36

# ------------------------------------------------------------------- venv
HOSTPY=$(host_python)
PLATFORM=(--platform manylinux2014_aarch64)
for ((m = 17; m <= GLIBC; m++)); do PLATFORM+=(--platform "manylinux_2_${m}_aarch64"); done
CROSS=(--only-binary=:all: "${PLATFORM[@]}" --implementation cp
    --python-version "$PYVER" --abi "$PYTAG")

mapfile -t REQS < <("$HOSTPY" - "$REPO/pyproject.toml" "$EXTRAS" "${SKIP_REQUIREMENTS[@]}" <<'PY'
import re, sys, tomllib
project = tomllib.load(open(sys.argv[1], "rb"))["project"]
extras, skip = sys.argv[2].split(","), set(sys.argv[3:])
optional = project.get("optional-dependencies", {})
seen, todo, reqs = set(), list(extras), list(project.get("dependencies", []))
while todo:
    extra = todo.pop()
    if extra in seen:
        continue
    seen.add(extra)
    for req in optional[extra]:
        self_ref = re.fullmatch(rf"{project['name']}\[(.*)\]", req)
        todo.extend(self_ref.group(1).split(",")) if self_ref else reqs.append(req)
for req in dict.fromkeys(reqs):
    if re.match(r"[A-Za-z0-9_.-]+", req).group(0).lower() not in skip:
        print(req)
PY
)
[[ ${#REQS[@]} -gt 0 ]] || die "no requirements read from pyproject.toml"

VENV="$ROOTFS/opt/venv"
SITE="$VENV/lib/$PYV/site-packages"
log "aarch64 wheels for ${REQS[*]}"
mkdir -p "$WHEELS"
"$HOSTPY" -m pip download -q --disable-pip-version-check -d "$WHEELS" "${CROSS[@]}" \
    "${REQS[@]}" >&2 || die "pip download of the aarch64 wheels failed"

rm -rf "$VENV.new"
mkdir -p "$VENV.new/bin" "$VENV.new/lib/$PYV/site-packages"
ln -s "/usr/bin/$PYV" "$VENV.new/bin/python"
ln -s python "$VENV.new/bin/python3"
ln -s python "$VENV.new/bin/$PYV"
printf 'home = /usr/bin\ninclude-system-site-packages = false\nversion = %s\nexecutable = /usr/bin/%s\n' \
    "$PYVER" "$PYV" >"$VENV.new/pyvenv.cfg"
NEWSITE="$VENV.new/lib/$PYV/site-packages"
log "installing them into /opt/venv (host pip, --target)"
"$HOSTPY" -m pip install -q --disable-pip-version-check --no-compile --no-index \
    --find-links "$WHEELS" --target "$NEWSITE" "${CROSS[@]}" "${REQS[@]}" >&2 \
    || die "pip install of the aarch64 wheels failed"
# The project like `pip install -e`: its dist-info (metadata and entry
# points, from pyproject.toml; no build in the checkout) and console scripts
# here, a .pth that run.sh points at the checkout (bind-mounted in the root fs).
"$HOSTPY" - "$REPO/pyproject.toml" "$NEWSITE" "$VENV.new/bin" <<'PY' || die "project metadata failed"
import ast, re, sys, tomllib
from pathlib import Path
pyproject = tomllib.load(open(sys.argv[1], "rb"))
project, root = pyproject["project"], Path(sys.argv[1]).parent
site, bindir = Path(sys.argv[2]), Path(sys.argv[3])
name, version = project["name"], project.get("version")
if version is None:  # dynamic: setuptools' attr = "package.__version__", read statically
    module, attr = pyproject["tool"]["setuptools"]["dynamic"]["version"]["attr"].rsplit(".", 1)
    base = root.joinpath(*module.split("."))
    source = base / "__init__.py" if base.is_dir() else base.with_suffix(".py")
    version = next(
        node.value.value
        for node in ast.parse(source.read_text()).body
        if isinstance(node, ast.Assign)
        and any(isinstance(t, ast.Name) and t.id == attr for t in node.targets)
        and isinstance(node.value, ast.Constant)
    )
info = site / f"{re.sub(r'[-_.]+', '_', name)}-{version}.dist-info"
info.mkdir()
(info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")
(info / "INSTALLER").write_text("hil_tests/arm64/setup.sh\n")
(info / "RECORD").write_text("")
scripts = project.get("scripts", {})
(info / "entry_points.txt").write_text(
    "[console_scripts]\n" + "".join(f"{k} = {v}\n" for k, v in scripts.items())
)
for script, target in scripts.items():
    module, func = target.split(":")
    path = bindir / script
    path.write_text(
        f"#!/opt/venv/bin/python\nimport sys\nfrom {module} import {func}\n"
        f"sys.exit({func}())\n"
    )
    path.chmod(0o755)
PY
# console scripts of the wheels (pytest, ...) made by the host pip name the
# host's python: point them at the venv's
if [[ -d $NEWSITE/bin ]]; then
    for f in "$NEWSITE"/bin/*; do
        [[ -f $f ]] || continue
        sed -i '1s|^#!.*python.*$|#!/opt/venv/bin/python|' "$f"
        mv "$f" "$VENV.new/bin/"
    done
    rmdir "$NEWSITE/bin" 2>/dev/null || true
fi
rm -rf "$VENV"
mv "$VENV.new" "$VENV"
if command -v "$PYV" >/dev/null 2>&1; then
    "$PYV" -m compileall -q -j0 -s "$ROOTFS" -p / "$SITE" >/dev/null 2>&1 \
        || log "note: some site-packages files did not byte-compile"
fi

{
    printf 'SETUP_KEY=%q\n' "$(key)"
    printf 'ARM64_PYTHON=%q\n' "$PYV"
    printf 'ARM64_ROOTFS=%q\n' "$ROOTFS"
} >"$STAMP.new"
mv "$STAMP.new" "$STAMP"
log "ready: $SUITE arm64 root fs with $PYV and /opt/venv, cache $CACHE"
