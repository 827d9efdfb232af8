#!/usr/bin/env bash
# Run the SocketCAN hardware-in-the-loop suite (pytest -m vcan) on a vcan0 interface.
#
#   tools/vcan_tests.sh [--install] [pytest args...]
#
# Where vcan0 already exists (a Linux laptop after `sudo modprobe vcan &&
# sudo ip link add dev vcan0 type vcan && sudo ip link set up vcan0`), the suite
# runs directly.  Otherwise -- this project's CI machines have no CAN support in
# their kernel at all -- it boots Debian's stock kernel, which has the vcan
# module, in a small QEMU VM with virtme-ng: the VM sees the host's file system
# read-only, creates vcan0, runs the suite with this same Python, and writes the
# results to a scratch folder shared read-write; tests marked realtime (a loop
# that must keep the wall clock against a MuJoCo world) are left out there, the
# emulated CPU being 20-50 times too slow for them (their lockstep twins, which
# no CPU speed changes, run there).  Software emulation is used
# (--disable-kvm): /dev/kvm here is a nested hypervisor under which a stock
# kernel does not boot.  A boot plus the suite takes one to three minutes.
#
# Exit status: pytest's when the suite ran; 3 when no vcan0 could be had (no VM
# tools, or the VM did not boot), with the reason on stderr.
#
# --install first installs what the VM needs (root, Debian): qemu-system-x86,
# kmod, can-utils, busybox-static, udev and linux-image-amd64 from apt, and
# virtme-ng from PyPI into the current Python.
set -euo pipefail
cd "$(dirname "$0")/.."
PYTHON="${PYTHON:-$(command -v python)}"

if [[ "${1:-}" == "--install" ]]; then
    shift
    export DEBIAN_FRONTEND=noninteractive
    if ! { apt-get update -qq && apt-get install -y -qq qemu-system-x86 kmod can-utils busybox-static \
            udev linux-image-amd64 >/dev/null && "$PYTHON" -m pip install --quiet virtme-ng; }; then
        echo "vcan_tests: could not install the VM's packages" >&2
        exit 3
    fi
fi

if [[ -e /sys/class/net/vcan0 ]]; then
    exec "$PYTHON" -m pytest -m vcan tests/hil "$@"
fi

VNG="$(dirname "$PYTHON")/vng"
[[ -x "$VNG" ]] || VNG="$(command -v vng || true)"
KERNEL="$(ls -1 /boot/vmlinuz-* 2>/dev/null | sort -V | tail -n 1 || true)"
if [[ -z "$VNG" || -z "$KERNEL" ]]; then
    echo "vcan_tests: no vcan0 here and no VM to make one (need virtme-ng and a kernel in /boot); run with --install" >&2
    exit 3
fi

OUT="$(mktemp -d)"
trap 'rm -rf "$OUT"' EXIT
# Arguments reach the VM's shell quoted.
ARGS="$(printf ' %q' "$@")"
INNER="set -e; modprobe vcan; ip link add dev vcan0 type vcan; ip link set up vcan0; \
cd $(printf %q "$PWD"); export PYTHONDONTWRITEBYTECODE=1 HYPOTHESIS_STORAGE_DIRECTORY=$OUT/hypothesis; \
set +e; $(printf %q "$PYTHON") -m pytest -m 'vcan and not realtime' -p no:cacheprovider tests/hil$ARGS > $OUT/pytest.log 2>&1; \
echo \$? > $OUT/rc"
echo "vcan_tests: booting $KERNEL in QEMU (software emulation) to run the vcan suite..."
PATH="$(dirname "$VNG"):$PATH" timeout 1200 "$VNG" --run "$KERNEL" --disable-kvm --memory 2G \
    --rwdir "$OUT" --exec "$INNER" > "$OUT/vm.log" 2>&1 || true
if [[ ! -f "$OUT/rc" ]]; then
    echo "vcan_tests: the VM did not run the suite; its log:" >&2
    tail -n 40 "$OUT/vm.log" >&2
    exit 3
fi
cat "$OUT/pytest.log"
exit "$(cat "$OUT/rc")"
