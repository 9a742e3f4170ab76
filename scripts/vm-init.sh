#!/bin/sh
# /init of the vcan test VM (copied into the initramfs by scripts/vcan-vm-test.sh):
# mount the pseudo file systems, load the CAN modules, bring up lo, vcan0 and vcan1, say
# which Python the image carries, run every test executable listed in /etc/vm-tests with
# the arguments in /etc/vm-test-args, print VM-TESTS-EXIT=<code> and power off. Everything
# goes to the serial console.
export PATH=/usr/sbin:/usr/bin:/sbin:/bin
export HOME=/tmp TMPDIR=/tmp RUST_BACKTRACE=1 VCAN_TESTS_STRICT=1
export LD_LIBRARY_PATH=/lib/x86_64-linux-gnu:/usr/lib/x86_64-linux-gnu

mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev
# No tmpfs over /tmp: the initramfs root is already writable RAM, and the test binaries
# sit at their host paths, which may be under /tmp (a CI clone there, say).
mkdir -p /tmp
mount -t tmpfs tmpfs /run
# Keep the kernel's messages off the console (tests print there).
echo 1 >/proc/sys/kernel/printk

setup_failed() {
    echo "VM-SETUP-FAILED: $*"
    echo "VM-TESTS-EXIT=2"
    poweroff -f
    exit 2
}

echo "VM-KERNEL=$(uname -r)"
# busybox's shell runs its own applets first; iproute2's ip (and tc, for the tests) is
# the one on PATH.
ip=$(which ip)
while read -r m; do
    [ -n "$m" ] || continue
    insmod "/lib/modules/$m.ko" || setup_failed "insmod $m"
done </lib/modules/order
"$ip" link set lo up || setup_failed "ip link set lo up"
# vcan0 for every test, vcan1 for the design on two buses.
for i in vcan0 vcan1; do
    "$ip" link add dev $i type vcan || setup_failed "ip link add dev $i type vcan"
    "$ip" link set up $i || setup_failed "ip link set up $i"
done
"$ip" -details link show vcan0
# Debian's python3.11 with python-can and canopen, for the drives of tests/vcan/canopen.rs
# emulated on that independent CANopen stack (absent with NO_PYTHON=1).
if [ -x /usr/bin/python3 ]; then
    echo "VM-PYTHON=$(/usr/bin/python3 --version 2>&1)"
else
    echo "VM-PYTHON=none"
fi

rc=0
cd /tmp
while read -r t; do
    [ -n "$t" ] || continue
    echo "VM-RUN ${t##*/}"
    # Arguments for the test harness, one a line (a test name filter, --nocapture, ...).
    set --
    while read -r a; do [ -n "$a" ] && set -- "$@" "$a"; done </etc/vm-test-args
    # One CPU, and every socket on vcan0 sees all traffic: run the tests one at a time.
    "$t" --test-threads=1 "$@"
    r=$?
    echo "VM-RUN-EXIT ${t##*/}=$r"
    [ "$r" = 0 ] || rc=1
done </etc/vm-tests
echo "VM-TESTS-EXIT=$rc"
sync
poweroff -f
