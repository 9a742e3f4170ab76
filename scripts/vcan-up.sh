#!/bin/sh
# Bring up a virtual CAN interface (default vcan0) on a Linux host whose kernel has CAN:
#   sudo scripts/vcan-up.sh [iface]
# Idempotent: an existing interface is left as it is and only set up. Then run
#   cargo test --features vcan-tests --test vcan -- socketcan::
# On a kernel without CAN (socket(AF_CAN) fails with EAFNOSUPPORT) use
# scripts/vcan-vm-test.sh instead, which runs the same tests in a QEMU micro-VM.
set -eu
iface=${1:-vcan0}

if [ "$(id -u)" != 0 ]; then
    echo "vcan-up.sh: needs root (modprobe, ip link add): sudo $0 $iface" >&2
    exit 1
fi
# can-raw is what the tests' raw sockets need; vcan pulls in can-dev.
for m in can can_raw vcan; do
    if ! modprobe "$m" 2>/dev/null && ! grep -qw "^$m" /proc/modules; then
        # Built into the kernel is fine too; absent is not.
        if [ ! -d "/sys/module/$m" ]; then
            echo "vcan-up.sh: kernel module $m is not available (no CAN in this kernel?); use scripts/vcan-vm-test.sh" >&2
            exit 1
        fi
    fi
done
if ! ip link show dev "$iface" >/dev/null 2>&1; then
    ip link add dev "$iface" type vcan
fi
ip link set up "$iface"
ip -details link show dev "$iface"
