#!/usr/bin/env bash
# setup.sh - prepare everything hil_tests/vcan_vm/run.sh needs to boot a
# throwaway QEMU/TCG Linux VM that has a real SocketCAN vcan0.
#
#   * installs the host tools that are missing (apt-get, as root):
#       qemu-system-x86 (the emulator), can-utils and iproute2 (used *inside*
#       the VM through the shared host root), xz-utils (kernel extraction)
#   * fetches a stock Debian kernel package (apt-get download + dpkg-deb -x,
#     never installed), cuts the uncompressed ELF vmlinux out of the bzImage
#     (fast PVH boot) and picks the CAN / 9p / virtio modules it needs
#   * fetches busybox-static the same way (not installed either) and builds a
#     small gzip'ed cpio initramfs whose /init mounts the host root over 9p,
#     brings up vcan0, chroots and runs the job that run.sh prepared
#
# Everything lands in ${PPC_VM_CACHE:-$HOME/.cache/ppc-embedded/vcan-vm}.
# Idempotent: once the cache is complete (and this file unchanged) a run
# only checks a stamp and exits.
#
# Knobs: PPC_VM_CACHE, PPC_VM_KERNEL_PKG (e.g. linux-image-6.1.0-58-amd64),
#        PPC_VM_FORCE_SETUP=1 (rebuild the initramfs/stamp; the kernel and
#        busybox downloads stay cached unless you delete the cache dir).
set -euo pipefail

SELF=$(readlink -f "${BASH_SOURCE[0]}")
CACHE=${PPC_VM_CACHE:-${HOME:-/root}/.cache/ppc-embedded/vcan-vm}
STAMP="$CACHE/vm.env"
export DEBIAN_FRONTEND=noninteractive LC_ALL=C

# Modules to put into the initramfs (dependencies are added automatically).
WANTED_MODULES=(
    virtio_pci 9pnet_virtio 9p
    can can_raw can_bcm can_gw can_isotp can_j1939 vcan vxcan
)
# command -> Debian package providing it (host side).
HOST_TOOLS=(
    qemu-system-x86_64:qemu-system-x86
    candump:can-utils cansend:can-utils cangen:can-utils
    ip:iproute2
    xz:xz-utils
    gzip:gzip
    timeout:coreutils
    dpkg-deb:dpkg
)

log() { printf 'vcan-vm setup: %s\n' "$*" >&2; }
die() { printf 'vcan-vm setup: ERROR: %s\n' "$*" >&2; exit 1; }

self_hash() { sha256sum "$SELF" | cut -d' ' -f1; }

have_host_tools() {
    local t
    for t in "${HOST_TOOLS[@]}"; do
        command -v "${t%%:*}" >/dev/null 2>&1 || return 1
    done
}

cache_ready() {
    [[ ${PPC_VM_FORCE_SETUP:-0} != 1 && -r $STAMP ]] && have_host_tools || return 1
    # shellcheck disable=SC1090
    (source "$STAMP" && [[ ${SETUP_HASH:-} == "$(self_hash)" && -r ${VM_KERNEL:-/nonexistent} && -r ${VM_INITRD:-/nonexistent} ]])
}

# ---------------------------------------------------------------- fast path
cache_ready && exit 0

APT_UPDATED=0
apt_update_once() {
    if [[ $APT_UPDATED == 0 ]]; then
        [[ $(id -u) == 0 ]] || die "need root to run apt-get update"
        log "apt-get update"
        apt-get update -qq >&2 || die "apt-get update failed"
        APT_UPDATED=1
    fi
}

# ------------------------------------------------------------ host packages
install_host_tools() {
    local t pkgs=() p
    for t in "${HOST_TOOLS[@]}"; do
        if ! command -v "${t%%:*}" >/dev/null 2>&1; then
            p=${t#*:}
            [[ " ${pkgs[*]-} " == *" $p "* ]] || pkgs+=("$p")
        fi
    done
    [[ ${#pkgs[@]} -gt 0 ]] || return 0
    [[ $(id -u) == 0 ]] || die "missing host packages (${pkgs[*]}); run this script as root once"
    apt_update_once
    log "apt-get install ${pkgs[*]}"
    apt-get install -y -qq --no-install-recommends "${pkgs[@]}" >&2 \
        || die "apt-get install ${pkgs[*]} failed"
    have_host_tools || die "host tools still missing after installing ${pkgs[*]}"
}

# apt-get download PKG into DIR (retrying once after apt-get update, since a
# stale/absent package list is the usual reason for failure).
apt_download() {
    local pkg=$1 dir=$2
    if ! (cd "$dir" && apt-get download -qq "$pkg" 2>&1 | grep -v 'Download is performed unsandboxed' >&2; exit "${PIPESTATUS[0]}"); then
        [[ $APT_UPDATED == 0 && $(id -u) == 0 ]] || die "apt-get download $pkg failed"
        apt_update_once
        (cd "$dir" && apt-get download -qq "$pkg" 2>&1 | grep -v 'Download is performed unsandboxed' >&2; exit "${PIPESTATUS[0]}") \
            || die "apt-get download $pkg failed"
    fi
    compgen -G "$dir/${pkg}_*.deb" >/dev/null || die "apt-get download $pkg produced no .deb"
}

# Name of the current stock amd64 kernel package, e.g. linux-image-6.1.0-58-amd64.
resolve_kernel_pkg() {
    local pkg
    if [[ -n ${PPC_VM_KERNEL_PKG:-} ]]; then
        echo "$PPC_VM_KERNEL_PKG"; return
    fi
    for attempt in 1 2; do
        pkg=$(apt-cache depends linux-image-amd64 2>/dev/null \
              | awk '$1 == "Depends:" && $2 ~ /^linux-image-[0-9]/ { print $2; exit }') || true
        if [[ -z $pkg ]]; then
            pkg=$(apt-cache search --names-only '^linux-image-[0-9.]+-[0-9]+-amd64$' 2>/dev/null \
                  | awk '{ print $1 }' | sort -V | tail -n 1) || true
        fi
        if [[ -n $pkg ]]; then echo "$pkg"; return; fi
        [[ $attempt == 1 && $(id -u) == 0 ]] || break
        apt_update_once
    done
    die "cannot find a linux-image-*-amd64 package (set PPC_VM_KERNEL_PKG)"
}

# -------------------------------------------------------------------- kernel
# Cut the compressed payload out of a bzImage and decompress it (what the
# kernel's scripts/extract-vmlinux does).  Prints nothing; writes $2.
extract_vmlinux() {
    local bz=$1 out=$2 off magic dec
    for magic in xz gzip; do
        case $magic in
            xz)   dec=(xz -dcq --single-stream); magic='\xfd7zXZ\x00' ;;
            gzip) dec=(gzip -dcq);               magic='\x1f\x8b\x08' ;;
        esac
        while read -r off; do
            [[ -n $off ]] || continue
            tail -c "+$((off + 1))" "$bz" | "${dec[@]}" >"$out.tmp" 2>/dev/null || true
            if [[ -s $out.tmp && $(head -c 4 "$out.tmp" | od -An -tx1 | tr -d ' \n') == 7f454c46 ]]; then
                mv "$out.tmp" "$out"
                return 0
            fi
        done < <(grep -obUaP "$magic" "$bz" 2>/dev/null | cut -d: -f1)
    done
    rm -f "$out.tmp"
    return 1
}

# Print the dependency list of one (uncompressed) module file.
module_depends() {
    tr '\0' '\n' <"$1" | sed -n 's/^depends=//p' | head -n 1 | tr ',' ' '
}

prepare_kernel() {
    local pkg=$1 kdir=$2 tmp deb root bz mroot
    if [[ -r $kdir/image && -r $kdir/modules.load && -r $kdir/wanted ]] \
        && [[ $(<"$kdir/wanted") == "${WANTED_MODULES[*]}" ]]; then
        return 0
    fi
    tmp=$(mktemp -d "$CACHE/tmp.kernel.XXXXXX")
    log "downloading $pkg"
    apt_download "$pkg" "$tmp"
    deb=$(compgen -G "$tmp/${pkg}_*.deb" | head -n 1)
    log "extracting $(basename "$deb")"
    root="$tmp/root"
    dpkg-deb -x "$deb" "$root"
    bz=$(compgen -G "$root/boot/vmlinuz-*" | head -n 1) || die "no /boot/vmlinuz-* in $deb"
    mroot=$(compgen -G "$root/lib/modules/*" | head -n 1) || die "no /lib/modules/* in $deb"
    rm -rf "$kdir.new"; mkdir -p "$kdir.new/modules"

    if extract_vmlinux "$bz" "$kdir.new/vmlinux"; then
        echo vmlinux >"$kdir.new/image"
    else
        log "WARNING: could not extract an ELF vmlinux; will boot the (slower) bzImage"
        cp "$bz" "$kdir.new/vmlinuz"
        echo vmlinuz >"$kdir.new/image"
    fi
    basename "$mroot" >"$kdir.new/release"

    # name -> path index of every module file (names normalised to '_').
    declare -A index=()
    local f n
    while IFS= read -r f; do
        n=${f##*/}; n=${n%%.ko*}; n=${n//-/_}
        index[$n]=$f
    done < <(find "$mroot/kernel" -name '*.ko' -o -name '*.ko.xz' -o -name '*.ko.zst' -o -name '*.ko.gz')

    # Depth-first resolution -> load order (dependencies first).  modules.dep
    # is not shipped in the .deb (depmod makes it at install time), so read
    # the depends= field of each module's .modinfo section instead.
    declare -A state=()
    local order=()
    visit() {
        local m=$1 src dst d
        [[ ${state[$m]:-} == "done" ]] && return 0
        [[ ${state[$m]:-} == busy ]] && die "module dependency cycle at $m"
        src=${index[$m]:-}
        [[ -n $src ]] || die "module $m not found in $pkg"
        state[$m]=busy
        dst="$kdir.new/modules/$m.ko"
        case $src in
            *.ko.xz)  xz -dc "$src" >"$dst" ;;
            *.ko.zst) command -v zstd >/dev/null || die "need zstd for $src"; zstd -dcq "$src" >"$dst" ;;
            *.ko.gz)  gzip -dc "$src" >"$dst" ;;
            *)        cp "$src" "$dst" ;;
        esac
        for d in $(module_depends "$dst"); do visit "${d//-/_}"; done
        state[$m]="done"
        order+=("$m")
    }
    for n in "${WANTED_MODULES[@]}"; do visit "$n"; done
    printf '%s\n' "${order[@]}" >"$kdir.new/modules.load"
    echo "${WANTED_MODULES[*]}" >"$kdir.new/wanted"

    rm -rf "$kdir"; mv "$kdir.new" "$kdir"
    rm -rf "$tmp"
}

# ------------------------------------------------------------------- busybox
prepare_busybox() {
    local out=$1 tmp deb
    [[ -x $out ]] && return 0
    tmp=$(mktemp -d "$CACHE/tmp.busybox.XXXXXX")
    log "downloading busybox-static"
    apt_download busybox-static "$tmp"
    deb=$(compgen -G "$tmp/busybox-static_*.deb" | head -n 1)
    dpkg-deb -x "$deb" "$tmp/root"
    [[ -x $tmp/root/bin/busybox ]] || die "no bin/busybox in $deb"
    mkdir -p "$(dirname "$out")"
    cp "$tmp/root/bin/busybox" "$out.new" && mv "$out.new" "$out"
    rm -rf "$tmp"
}

# ----------------------------------------------------------------- initramfs
write_init() {
    cat >"$1" <<'INIT'
#!/bin/busybox sh
# PID 1 of the throwaway vcan VM (generated by hil_tests/vcan_vm/setup.sh).
# Two 9p shares: "job" (run.sh's job directory, uncached: cmd.sh, rc, ...)
# and "hostroot" (the host's /, cached, becomes the chroot).
/bin/busybox mkdir -p /proc /sys /dev /mnt /job /sbin /usr/bin /usr/sbin
/bin/busybox --install -s
export PATH=/sbin:/usr/sbin:/bin:/usr/bin
mount -t devtmpfs devtmpfs /dev 2>/dev/null
exec </dev/console >/dev/console 2>&1
mount -t proc proc /proc
mount -t sysfs sysfs /sys

JOB= DEBUG=0 CACHE=loose MSIZE=512000 CLOCKFUDGE=0.1
for arg in $(cat /proc/cmdline); do
    case $arg in
        ppc.job=*)        JOB=${arg#*=} ;;
        ppc.debug=*)      DEBUG=${arg#*=} ;;
        ppc.cache=*)      CACHE=${arg#*=} ;;
        ppc.msize=*)      MSIZE=${arg#*=} ;;
        ppc.clockfudge=*) CLOCKFUDGE=${arg#*=} ;;
    esac
done
if [ "$DEBUG" = 1 ]; then
    PS4='+[$(cut -d" " -f1 /proc/uptime)] '   # uptime-stamped trace
    set -x
fi

say() { echo "[vcan-vm] $*"; }
halt_vm() {
    sync
    [ "$DEBUG" = 1 ] || echo 0 >/proc/sys/kernel/printk 2>/dev/null  # no "reboot: Power down"
    poweroff -f
    echo o >/proc/sysrq-trigger
    sleep 10
}
JOBOK=0
fail() {
    say "FATAL: $*"
    [ "$JOBOK" = 1 ] && echo "$*" >/job/guest-error
    halt_vm
}

while read -r m; do
    [ -n "$m" ] || continue
    insmod "/lib/modules/$m.ko" || fail "insmod $m failed"
done </modules.load

OPTS="trans=virtio,version=9p2000.L,msize=$MSIZE"
mount -t 9p -o "$OPTS,cache=none" job /job || fail "cannot mount the job directory over 9p"
JOBOK=1
[ -n "$JOB" ] || fail "no ppc.job= on the kernel command line"
mount -t 9p -o "$OPTS,cache=$CACHE" hostroot /mnt || fail "cannot mount the host root over 9p"
mount -o bind /job "/mnt$JOB" || fail "cannot bind the job directory into the chroot"
[ -x /job/cmd.sh ] || fail "job script $JOB/cmd.sh not found"

hostname ppc-vcan-vm
ip link set lo up
if ! ip link add dev vcan0 type vcan 2>/dev/null; then
    for d in /usr/sbin/ip /sbin/ip /usr/bin/ip /bin/ip ""; do  # iproute2 in the chroot
        [ -n "$d" ] || fail "cannot create vcan0"
        [ -x "/mnt$d" ] && chroot /mnt "$d" link add dev vcan0 type vcan && break
    done
fi
ip link set vcan0 up || fail "cannot bring vcan0 up"

mount -t proc proc /mnt/proc || fail "mount proc in chroot"
mount -t sysfs sysfs /mnt/sys || fail "mount sysfs in chroot"
mount -t devtmpfs devtmpfs /mnt/dev || fail "mount dev in chroot"
mkdir -p /mnt/dev/pts /mnt/dev/shm
mount -t devpts -o newinstance,ptmxmode=0666 devpts /mnt/dev/pts
ln -sf pts/ptmx /mnt/dev/ptmx 2>/dev/null
mount -t tmpfs -o mode=1777 tmpfs /mnt/dev/shm

# Step the clock to the host's: the 9p server stamps a file we touch with the
# host's current time (ns resolution; the RTC only gives whole seconds).  The
# time spent between the touch and the clock_settime is added back.
u0=$(cut -d' ' -f1 /proc/uptime)
if touch /job/clock && m=$(stat -c '%Y %y' /job/clock); then
    set -- $m
    t=$(awk -v s="$1" -v f="0.${3#*.}" -v a="$u0" -v b="$(cut -d' ' -f1 /proc/uptime)" -v k="$CLOCKFUDGE" \
        'BEGIN { printf "%.6f", s + f + (b - a) + k }')
    # absolute path: a bare "date" would run busybox's applet, which cannot do
    # fractional seconds
    for d in /usr/bin/date /bin/date; do
        [ -x "/mnt$d" ] && chroot /mnt "$d" -u -s "@$t" >/dev/null 2>&1 && break
    done || date -u -s "@${t%.*}" >/dev/null 2>&1
fi

# Output: raw (no \n -> \r\n); the command's stdio is the serial console.
stty -onlcr </dev/ttyS0 2>/dev/null
[ -r /job/stty ] && stty $(cat /job/stty) </dev/ttyS0 2>/dev/null
[ "$DEBUG" = 1 ] && say "starting job"
setsid -c chroot /mnt "$JOB/cmd.sh" </dev/ttyS0 >/dev/ttyS0 2>&1
rc=$?
[ "$DEBUG" = 1 ] && say "job exited with $rc"

# Like a normal shutdown: let leftover background processes (loggers such as
# candump) exit on SIGTERM and flush their files, then kill the rest.
user_procs_left() {
    for d in /proc/[0-9]*; do
        [ "$d" = /proc/1 ] && continue
        line=
        { read -r line <"$d/cmdline"; } 2>/dev/null   # empty for kernel threads
        [ -n "$line" ] && return 0
    done
    return 1
}
if user_procs_left; then
    [ "$DEBUG" = 1 ] && say "terminating leftover processes"
    kill -TERM -1 2>/dev/null
    i=0
    while [ $i -lt 30 ] && user_procs_left; do sleep 0.1; i=$((i + 1)); done
    kill -KILL -1 2>/dev/null
fi
sync
echo "$rc" >/job/rc || say "cannot write exit code $rc"
halt_vm
INIT
    chmod 755 "$1"
}

build_initramfs() {
    local kdir=$1 bb=$2 out=$3 st
    st=$(mktemp -d "$CACHE/tmp.initramfs.XXXXXX")
    mkdir -p "$st/bin" "$st/dev" "$st/proc" "$st/sys" "$st/mnt" "$st/lib/modules"
    cp "$bb" "$st/bin/busybox"
    cp "$kdir"/modules/*.ko "$st/lib/modules/"
    cp "$kdir/modules.load" "$st/modules.load"
    write_init "$st/init"
    # Initial console for /init (the kernel opens /dev/console before /init
    # runs).  Needs root; without it /init reopens its stdio itself.
    mknod -m 600 "$st/dev/console" c 5 1 2>/dev/null || true
    (cd "$st" && find . -mindepth 1 | LC_ALL=C sort | "$bb" cpio -o -H newc -R 0:0 2>/dev/null) \
        | gzip -6 >"$out.new"
    mv "$out.new" "$out"
    rm -rf "$st"
}

# ---------------------------------------------------------------------- main
mkdir -p "$CACHE"
exec 9>"$CACHE/.lock"
flock 9 2>/dev/null || true   # serialise concurrent setups (flock is util-linux)
cache_ready && exit 0         # another setup finished while we waited
rm -rf "$CACHE"/tmp.*

install_host_tools

KPKG=""
if [[ -z ${PPC_VM_KERNEL_PKG:-} && -r $CACHE/kernel.pkg ]]; then
    KPKG=$(cat "$CACHE/kernel.pkg")
    [[ -r $CACHE/kernel/$KPKG/modules.load ]] || KPKG=""
fi
[[ -n $KPKG ]] || KPKG=$(resolve_kernel_pkg)
KDIR="$CACHE/kernel/$KPKG"
prepare_kernel "$KPKG" "$KDIR"
echo "$KPKG" >"$CACHE/kernel.pkg"

BUSYBOX="$CACHE/busybox/busybox"
prepare_busybox "$BUSYBOX"

INITRD="$CACHE/initramfs-$KPKG.cpio.gz"
log "building initramfs ($(wc -l <"$KDIR/modules.load") modules)"
build_initramfs "$KDIR" "$BUSYBOX" "$INITRD"

{
    printf 'SETUP_HASH=%q\n' "$(self_hash)"
    printf 'VM_KERNEL_PKG=%q\n' "$KPKG"
    printf 'VM_KERNEL_RELEASE=%q\n' "$(cat "$KDIR/release")"
    printf 'VM_KERNEL=%q\n' "$KDIR/$(cat "$KDIR/image")"
    printf 'VM_INITRD=%q\n' "$INITRD"
} >"$STAMP.new"
mv "$STAMP.new" "$STAMP"
log "ready: $KPKG ($(cat "$KDIR/image")), cache $CACHE"
