#!/usr/bin/env bash
# Run the SocketCAN hardware-in-the-loop suite (pytest -m vcan) on a vcan0 interface.
#
#   tools/vcan_tests.sh [--install] [pytest args...]
#
# Where vcan0 already exists (a Linux laptop after `sudo modprobe vcan &&
# sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0`), the whole
# suite runs directly.  Otherwise -- this project's CI machines have no CAN
# support in their kernel at all -- it boots a kernel that has the vcan module
# and runs the suite there with this same Python, on the host's file system
# (read-only; the results go to a scratch folder shared read-write):
#
# 1. User-Mode Linux (Debian's user-mode-linux: the kernel is a program, its
#    processes run on the host's CPU at its speed; the root file system is the
#    host's through hostfs).  It boots in about 10 s and runs the suite in about
#    two minutes.  Its system calls pass through ptrace (about 0.2 ms each here,
#    a UDP round trip on loopback about 1 ms).
# 2. Where UML is missing or does not boot: Debian's stock kernel in a small
#    QEMU VM with virtme-ng, in software emulation (--disable-kvm: /dev/kvm here
#    is a nested hypervisor under which a stock kernel does not boot), 20-50
#    times slower than the host; the suite takes ten to twenty minutes there.
#
# In either, tests marked realtime (a loop that must keep the wall clock) are
# left out: neither keeps time.  Their lockstep twins, whose outcome no speed
# changes, run there.
#
# Exit status: pytest's when the suite ran; 3 when no vcan0 could be had (no
# kernel to boot, or it did not boot), with the reason on stderr.
#
# --install first installs what is needed (root, Debian): user-mode-linux and
# kmod from apt; and only when UML does not boot here, qemu-system-x86, kmod,
# can-utils, busybox-static, udev and linux-image-amd64 from apt and virtme-ng
# from PyPI into the current Python.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-$(command -v python)}"
INSTALL=0
if [[ "${1:-}" == "--install" ]]; then
    INSTALL=1
    shift
fi
export DEBIAN_FRONTEND=noninteractive
# insmod and ip live in sbin, which a non-login PATH may lack
export PATH="$PATH:/usr/sbin:/sbin"

if [[ -e /sys/class/net/vcan0 ]]; then
    exec "$PYTHON" -m pytest -m vcan tests/hil "$@"
fi

OUT="$(mktemp -d)"
trap 'rm -rf "$OUT"' EXIT
mkdir -p "$OUT/shared"
# Arguments reach the guest's shell quoted.
ARGS="$(printf ' %q' "$@")"
SUITE="cd $(printf %q "$PWD"); set +e; $(printf %q "$PYTHON") -m pytest -m 'vcan and not realtime' \
-p no:cacheprovider tests/hil$ARGS"

run_uml() {
    local uml modules
    uml="$(command -v linux.uml || true)"
    [[ -x "$uml" ]] || uml=/usr/bin/linux.uml
    if [[ ! -x "$uml" && $INSTALL -eq 1 ]]; then
        apt-get update -qq >/dev/null 2>&1 || true
        apt-get install -y -qq user-mode-linux kmod iproute2 >/dev/null 2>&1 || true
    fi
    modules="$(ls -1d /usr/lib/uml/modules/*/kernel 2>/dev/null | sort -V | tail -n 1 || true)"
    if [[ ! -x "$uml" || -z "$modules" ]] || ! command -v insmod >/dev/null || ! command -v ip >/dev/null; then
        echo "vcan_tests: no User-Mode Linux here (apt-get install user-mode-linux kmod iproute2)" >&2
        return 1
    fi
    # The guest's init: hostfs root read-only, a tmpfs for what the tests write, the scratch folder shared.
    cat > "$OUT/init.sh" <<EOF
#!/bin/sh
export PATH="$PATH"
mount -t proc proc /proc
mount -t sysfs sys /sys
for m in drivers/net/can/dev/can-dev net/can/can net/can/can-raw drivers/net/can/vcan; do
    insmod "$modules/\$m.ko" || { echo "insmod \$m failed"; poweroff -f; }
done
mount -t tmpfs tmpfs /mnt
mkdir -p /mnt/shared /mnt/tmp /mnt/home /dev/shm
mount -t hostfs none /mnt/shared -o "$OUT/shared"
mount -t tmpfs tmpfs /dev/shm
ip link set up lo
ip link add dev vcan0 type vcan && ip link set up vcan0
export HOME=/mnt/home TMPDIR=/mnt/tmp PYTHONDONTWRITEBYTECODE=1 HYPOTHESIS_STORAGE_DIRECTORY=/mnt/tmp/hypothesis
$SUITE > /mnt/shared/pytest.log 2>&1
echo \$? > /mnt/shared/rc
poweroff -f
EOF
    chmod +x "$OUT/init.sh"
    echo "vcan_tests: booting User-Mode Linux ($uml) to run the vcan suite..."
    TMPDIR="$OUT" timeout 1200 "$uml" mem=2G root=/dev/root rootfstype=hostfs rootflags=/ ro \
        init="$OUT/init.sh" con=null > "$OUT/uml.log" 2>&1 < /dev/null || true
    if [[ ! -f "$OUT/shared/rc" ]]; then
        echo "vcan_tests: User-Mode Linux did not run the suite; its log:" >&2
        tail -n 20 "$OUT/uml.log" >&2
        return 1
    fi
}

run_qemu() {
    local vng kernel
    if [[ $INSTALL -eq 1 ]]; then
        if ! { apt-get update -qq && apt-get install -y -qq qemu-system-x86 kmod can-utils busybox-static \
                udev linux-image-amd64 >/dev/null && "$PYTHON" -m pip install --quiet virtme-ng; }; then
            echo "vcan_tests: could not install the VM's packages" >&2
            return 1
        fi
    fi
    vng="$(dirname "$PYTHON")/vng"
    [[ -x "$vng" ]] || vng="$(command -v vng || true)"
    kernel="$(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -V | tail -n 1 || true)"
    if [[ -z "$vng" || -z "$kernel" ]]; then
        echo "vcan_tests: no VM to make vcan0 in (need virtme-ng and a kernel in /boot); run with --install" >&2
        return 1
    fi
    local inner="set -e; modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0; \
export PYTHONDONTWRITEBYTECODE=1 HYPOTHESIS_STORAGE_DIRECTORY=$OUT/shared/hypothesis; \
$SUITE > $OUT/shared/pytest.log 2>&1; echo \$? > $OUT/shared/rc"
    echo "vcan_tests: booting $kernel in QEMU (software emulation) to run the vcan suite..."
    PATH="$(dirname "$vng"):$PATH" timeout 1800 "$vng" --run "$kernel" --disable-kvm --memory 2G \
        --rwdir "$OUT/shared" --exec "$inner" > "$OUT/vm.log" 2>&1 || true
    if [[ ! -f "$OUT/shared/rc" ]]; then
        echo "vcan_tests: the VM did not run the suite; its log:" >&2
        tail -n 40 "$OUT/vm.log" >&2
        return 1
    fi
}

if ! run_uml && ! run_qemu; then
    exit 3
fi
cat "$OUT/shared/pytest.log"
exit "$(cat "$OUT/shared/rc")"
