#!/usr/bin/env bash
# Run the vcan test binary (tests/vcan/, feature `vcan-tests`) against real SocketCAN
# in a QEMU micro-VM, for hosts whose kernel has no CAN (no KVM needed: TCG emulation).
#
#   scripts/vcan-vm-test.sh [TEST-HARNESS-ARGS...]    e.g. scripts/vcan-vm-test.sh frames_go
#
# What it does:
#  1. builds the test executable: cargo test --no-run --features vcan-tests --test vcan
#     --message-format=json (plus the crate's binary, for tests that spawn it);
#  2. makes sure qemu-system-x86_64, a static busybox and cpio are there (as root it
#     apt-get installs qemu-system-x86 busybox-static cpio if missing);
#  3. fetches Debian's linux-image-6.1.0-*-amd64 once (apt-get download, dpkg-deb -x) and
#     keeps only vmlinuz and the modules can, can-raw, can-dev, vcan, sch_plug (plus their
#     dependencies, decompressed) in the cache, $VM_CACHE or ~/.cache/tendon-teleop-vm;
#  4. fetches once, for the CANopen drive emulated on an independent stack
#     (tests/vcan/canopen_drive.py): Debian's python3-can and the packages it depends on
#     (apt-get download, dpkg-deb -x) and canopen 2.4.1 from PyPI (pip download, the wheel
#     unpacked), compiled to bytecode, into the cache's python/canopen-2.4.1/;
#  5. assembles an initramfs: busybox and its applet links, iproute2's ip and tc, the test
#     executables at their host paths (stripped of debug info), every shared library they
#     need (ldd, with the dynamic loader), the modules, /init (scripts/vm-init.sh), and the
#     host's Debian python3.11: the interpreter, its standard library less what no test
#     imports (test, idlelib, tkinter, ensurepip, lib2to3, distutils, ...), the libraries of
#     its extension modules, the cached packages in /usr/lib/python3/dist-packages, and the
#     emulator and the EDS files at their host paths (NO_PYTHON=1 leaves Python out);
#  6. boots it with a hard timeout, tees the serial console to
#     $CARGO_TARGET_DIR/vm/console.log (kernel chatter filtered from the terminal), and
#     exits non-zero when a test fails, the VM-TESTS-EXIT marker is missing, or the VM
#     does not finish.
#
# Environment: VM_CACHE (download cache), VM_TIMEOUT (seconds, default 900), KERNEL_PKG
# (e.g. linux-image-6.1.0-58-amd64; default: what linux-image-amd64 depends on, or the
# one already cached), VM_MEM (default 1G), VM_CPUS (default 2: with one, the real-time
# threads of serve and mock-drives starve everything else in the emulated VM), NO_INSTALL=1
# (never apt-get), NO_PYTHON=1 (no Python in the VM: the tests of tests/vcan/canopen.rs
# then fail, as strict tests do when what they need is missing).
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
cd "$root"
target=${CARGO_TARGET_DIR:-$root/target}
cache=${VM_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/tendon-teleop-vm}
vm_timeout=${VM_TIMEOUT:-900}
out=$target/vm
modules=(can can-raw can-dev vcan sch_plug)
t_start=$(date +%s)

say() { printf 'vcan-vm-test: %s\n' "$*" >&2; }
die() { say "error: $*"; exit 1; }
elapsed() { echo "$(( $(date +%s) - t_start ))s"; }

# --- 1. the test executables --------------------------------------------------------
say "building the vcan test binary"
json=$(cargo test --no-run --features vcan-tests --test vcan --message-format=json-render-diagnostics) \
    || die "cargo test --no-run failed"
# The executable of the test target vcan and those of the crate's binaries (for CARGO_BIN_EXE_*).
mapfile -t tests < <(jq -r 'select(.reason == "compiler-artifact" and .executable != null
        and (.target.kind | index("test")) and .target.name == "vcan") | .executable' <<<"$json")
mapfile -t bins < <(jq -r 'select(.reason == "compiler-artifact" and .executable != null
        and (.target.kind | index("bin"))) | .executable' <<<"$json")
[ ${#tests[@]} -gt 0 ] || die "no vcan test executable in cargo's output"
say "test executables: $(printf '%s ' "${tests[@]##*/}")($(elapsed))"

# --- 2. host tools --------------------------------------------------------------------
need_pkgs=()
command -v qemu-system-x86_64 >/dev/null || need_pkgs+=(qemu-system-x86)
busybox=$(command -v busybox || true)
if [ -z "$busybox" ] || ldd "$busybox" >/dev/null 2>&1; then need_pkgs+=(busybox-static); fi
command -v cpio >/dev/null || need_pkgs+=(cpio)
command -v ip >/dev/null && command -v tc >/dev/null || need_pkgs+=(iproute2)
command -v jq >/dev/null || need_pkgs+=(jq)
# The emulated drive runs on Debian's python3.11 (its own, not another build on PATH): the
# interpreter and its standard library, and pip to fetch the canopen wheel.
py=/usr/bin/python3.11
py_lib=/usr/lib/python3.11
if [ "${NO_PYTHON:-}" != 1 ]; then
    [ -x "$py" ] && [ -d "$py_lib/asyncio" ] && [ -d "$py_lib/lib-dynload" ] || need_pkgs+=(python3.11)
    "$py" -m pip --version >/dev/null 2>&1 || need_pkgs+=(python3-pip)
fi
apt_updated=
apt_update() { [ -n "$apt_updated" ] || { apt-get update -qq >&2; apt_updated=1; }; }
if [ ${#need_pkgs[@]} -gt 0 ]; then
    [ "$(id -u)" = 0 ] && [ "${NO_INSTALL:-}" != 1 ] || die "missing: ${need_pkgs[*]} (apt-get install ${need_pkgs[*]})"
    say "installing ${need_pkgs[*]}"
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -qq --no-install-recommends "${need_pkgs[@]}" >&2 \
        || { apt_update; apt-get install -y -qq --no-install-recommends "${need_pkgs[@]}" >&2; }
    busybox=$(command -v busybox)
fi
ldd "$busybox" >/dev/null 2>&1 && die "$busybox is dynamically linked; install busybox-static"

# --- 3. the kernel and its CAN modules (cached) -------------------------------------------
mkdir -p "$cache"
kdir=
if [ -z "${KERNEL_PKG:-}" ]; then
    # Reuse the newest kernel already cached (no network on cached runs).
    kdir=$(find "$cache" -mindepth 2 -maxdepth 2 -name .complete -printf '%h\n' 2>/dev/null | sort -V | tail -n1)
fi
if [ -z "$kdir" ]; then
    pkg=${KERNEL_PKG:-}
    if [ -z "$pkg" ]; then
        find_pkg() {
            apt-cache depends linux-image-amd64 2>/dev/null | awk '$1 == "Depends:" && $2 ~ /^linux-image-[0-9]/ {print $2; exit}'
        }
        pkg=$(find_pkg)
        if [ -z "$pkg" ]; then apt_update; pkg=$(find_pkg); fi
        # Fallback: the newest generic (not cloud, not rt) 6.1 image apt knows.
        [ -n "$pkg" ] || pkg=$(apt-cache search --names-only '^linux-image-6\.1\.0-[0-9]+-amd64$' | awk '{print $1}' | sort -V | tail -n1)
        [ -n "$pkg" ] || die "no linux-image-*-amd64 package known to apt (apt-get update?)"
    fi
    case $pkg in *cloud*) die "$pkg: the cloud flavour has no CAN modules";; esac
    kver=${pkg#linux-image-}
    kdir=$cache/$kver
    say "fetching $pkg"
    tmp=$(mktemp -d "$cache/dl.XXXXXX")
    trap 'rm -rf "$tmp"' EXIT
    # apt-get download writes to the current directory; as root it warns that the _apt
    # sandbox user cannot write there, which is harmless.
    (cd "$tmp" && { apt-get download "$pkg" 2>/dev/null || { apt_update; apt-get download "$pkg"; }; }) >&2 \
        || die "apt-get download $pkg failed"
    dpkg-deb -x "$tmp"/"$pkg"_*.deb "$tmp/x"
    rm -rf "$kdir"; mkdir -p "$kdir/modules"
    cp "$tmp/x/boot/vmlinuz-$kver" "$kdir/vmlinuz"
    moddir=$tmp/x/lib/modules/$kver
    [ -d "$moddir" ] || die "$pkg has no /lib/modules/$kver"
    # Module file by name (- and _ are the same to the kernel), decompressed.
    modfile() { find "$moddir/kernel" -regextype posix-extended -regex ".*/$(echo "$1" | sed 's/[-_]/[-_]/g')\.ko(\.xz|\.zst|\.gz)?" | head -n1; }
    declare -A done_mod=()
    order=()
    add_mod() {  # depth first: dependencies before the module
        local name=${1//_/-} f deps d
        [ -z "${done_mod[$name]:-}" ] || return 0
        done_mod[$name]=1
        f=$(modfile "$name")
        [ -n "$f" ] || die "module $name not in $pkg"
        case $f in
            *.xz) xz -dc "$f" >"$kdir/modules/$name.ko";;
            *.zst) zstd -qdc "$f" >"$kdir/modules/$name.ko";;
            *.gz) gzip -dc "$f" >"$kdir/modules/$name.ko";;
            *) cp "$f" "$kdir/modules/$name.ko";;
        esac
        deps=$(tr '\0' '\n' <"$kdir/modules/$name.ko" | sed -n 's/^depends=//p' | head -n1)
        for d in ${deps//,/ }; do add_mod "$d"; done
        order+=("$name")
    }
    for m in "${modules[@]}"; do add_mod "$m"; done
    printf '%s\n' "${order[@]}" >"$kdir/modules/order"
    rm -rf "$tmp"; trap - EXIT
    touch "$kdir/.complete"
    say "cached $(basename "$kdir"): vmlinuz, modules $(tr '\n' ' ' <"$kdir/modules/order")($(elapsed))"
fi
kver=$(basename "$kdir")

# --- 4. python-can and canopen for the emulated drive (cached) -------------------------------
canopen_version=2.4.1
# python3-can and its Depends (Debian bookworm: 4.1.0-1 and the versions beside it).
py_debs=(python3-can python3-pkg-resources python3-typing-extensions python3-packaging
         python3-msgpack python3-wrapt python3-serial)
# One level deeper than the kernels (a kernel is a directory of the cache with .complete).
pysite=$cache/python/canopen-$canopen_version
if [ "${NO_PYTHON:-}" != 1 ] && [ ! -e "$pysite/.complete" ]; then
    say "fetching ${py_debs[*]} (Debian) and canopen==$canopen_version (PyPI)"
    tmp=$(mktemp -d "$cache/dl.XXXXXX")
    trap 'rm -rf "$tmp"' EXIT
    (cd "$tmp" && { apt-get download "${py_debs[@]}" 2>/dev/null || { apt_update; apt-get download "${py_debs[@]}"; }; }) >&2 \
        || die "apt-get download ${py_debs[*]} failed"
    "$py" -m pip download --quiet --disable-pip-version-check --no-deps --only-binary=:all: \
        --dest "$tmp" "canopen==$canopen_version" >&2 || die "pip download canopen==$canopen_version failed"
    rm -rf "$pysite"; mkdir -p "$pysite/dist-packages"
    for d in "$tmp"/*.deb; do
        dpkg-deb -x "$d" "$tmp/x"
        printf '%s\n' "$(dpkg-deb -f "$d" Package)=$(dpkg-deb -f "$d" Version)" >>"$pysite/versions"
    done
    cp -a "$tmp/x/usr/lib/python3/dist-packages/." "$pysite/dist-packages/"
    "$py" -m zipfile -e "$tmp"/canopen-"$canopen_version"-py3-none-any.whl "$pysite/dist-packages/"
    echo "canopen=$canopen_version" >>"$pysite/versions"
    # Bytecode once here, not at every import under TCG (unchecked: the copies' mtimes differ).
    "$py" -m compileall -q -j 0 --invalidation-mode unchecked-hash "$pysite/dist-packages" >/dev/null \
        || die "compileall of $pysite failed"
    "$py" -S -c "import sys; sys.path.insert(0, sys.argv[1]); import can, canopen
assert canopen.__version__ == sys.argv[2], canopen.__version__" "$pysite/dist-packages" "$canopen_version" \
        || die "the fetched python-can / canopen do not import"
    rm -rf "$tmp"; trap - EXIT
    touch "$pysite/.complete"
    say "cached $(tr '\n' ' ' <"$pysite/versions")($(elapsed))"
fi

# --- 5. the initramfs -------------------------------------------------------------------
rm -rf "$out"; mkdir -p "$out/root"
r=$out/root
mkdir -p "$r"/{bin,sbin,usr/bin,usr/sbin,proc,sys,dev,tmp,run,etc,lib/modules}
cp "$busybox" "$r/bin/busybox"
for a in $("$busybox" --list); do
    [ -e "$r/bin/$a" ] || ln -s busybox "$r/bin/$a"
done
cp "$kdir"/modules/*.ko "$kdir/modules/order" "$r/lib/modules/"

# Copy a file to the same absolute path inside the image, with every library it needs.
declare -A copied=()
add_file() {
    local src=$1 dst=$r$1 strip=${2:-}
    [ -z "${copied[$src]:-}" ] || return 0
    copied[$src]=1
    mkdir -p "$(dirname "$dst")"
    if [ -n "$strip" ] && command -v objcopy >/dev/null; then
        objcopy --strip-debug "$src" "$dst" 2>/dev/null || cp -L "$src" "$dst"
    else
        cp -L "$src" "$dst"
    fi
    add_libs "$src"
}
# Every shared library that file $1 (anywhere) needs, at its host path in the image.
add_libs() {
    local lib
    # ldd lines: "libc.so.6 => /lib/x86_64-linux-gnu/libc.so.6 (0x...)" and "/lib64/ld-linux-x86-64.so.2 (0x...)".
    while read -r lib; do
        [ -n "$lib" ] && add_file "$lib"
    done < <(ldd "$1" 2>/dev/null | awk '$2 == "=>" && $3 ~ /^\// {print $3} $1 ~ /^\// {print $1}')
}
for t in "${tests[@]}" "${bins[@]}"; do add_file "$t" strip; done
add_file "$(command -v ip)"
add_file "$(command -v tc)"

# Python for tests/vcan/canopen_drive.py: Debian's interpreter and standard library at their
# host paths, less the parts no test imports; the libraries of the extension modules; the
# cached packages where Debian's python3-can lives; the emulator and the EDS files. Without
# _ssl and _hashlib (and so OpenSSL's 5 MB): asyncio does without ssl, hashlib falls back
# on its built-in digests, and nothing here speaks TLS.
if [ "${NO_PYTHON:-}" != 1 ]; then
    add_file "$py"
    ln -sf python3.11 "$r/usr/bin/python3"
    py_prune=(test idlelib tkinter turtledemo ensurepip lib2to3 pydoc_data distutils venv
              unittest curses dbm multiprocessing xmlrpc "config-3.11-*" site-packages
              dist-packages pydoc.py turtle.py "__pycache__/pydoc.*" "__pycache__/turtle.*"
              "lib-dynload/_codecs_*" "lib-dynload/_multibytecodec*"
              "lib-dynload/_test*" "lib-dynload/_xxtest*" "lib-dynload/xxlimited*"
              "lib-dynload/_ctypes_test*" "lib-dynload/_curses*" "lib-dynload/readline*"
              "lib-dynload/audioop*" "lib-dynload/ossaudiodev*" "lib-dynload/nis*"
              "lib-dynload/_dbm*" "lib-dynload/_ssl*" "lib-dynload/_hashlib*")
    tar -C / -cf - "${py_prune[@]/#/--exclude=${py_lib#/}/}" "${py_lib#/}" etc/python3.11 \
        | tar -C "$r" -xf - || die "copying $py_lib failed"
    mkdir -p "$r/usr/lib/python3"
    cp -a "$pysite/dist-packages" "$r/usr/lib/python3/"
    while read -r so; do add_libs "$so"; done < <(find "$r$py_lib/lib-dynload" "$r/usr/lib/python3/dist-packages" -name '*.so')
    for f in "$root"/tests/vcan/*.py "$root"/tests/vcan/*.eds "$root"/config/eds/*.eds; do
        [ -e "$f" ] || continue
        mkdir -p "$r$(dirname "$f")"; cp "$f" "$r$f"
    done
fi

# /init, and the test list with the harness arguments.
cp "$root/scripts/vm-init.sh" "$r/init"
chmod +x "$r/init"
printf '%s\n' "${tests[@]}" >"$r/etc/vm-tests"
printf '%s\n' "$@" >"$r/etc/vm-test-args"
(cd "$r" && find . -print0 | cpio --null -o -H newc --quiet) | gzip -1 >"$out/initrd.cpio.gz"
say "initramfs $(du -h "$out/initrd.cpio.gz" | cut -f1) for kernel $kver ($(elapsed))"
rm -rf "$r"

# --- 6. boot ---------------------------------------------------------------------------
log=$out/console.log
say "booting the VM (TCG, timeout ${vm_timeout}s); console log: $log"
set +e
timeout --kill-after=10 "$vm_timeout" qemu-system-x86_64 \
    -accel tcg -cpu max -m "${VM_MEM:-1G}" -smp "${VM_CPUS:-2}" \
    -nodefaults -no-user-config -display none -no-reboot \
    -serial stdio -monitor none \
    -kernel "$kdir/vmlinuz" -initrd "$out/initrd.cpio.gz" \
    -append "console=ttyS0 quiet loglevel=3 panic=-1 rdinit=/init" \
    </dev/null 2>"$out/qemu.stderr" \
    | tr -d '\r' | tee "$log" \
    | grep --line-buffered -Ev '^\[ *[0-9]+\.[0-9]+\] |^\x1b' >&2
qemu_rc=${PIPESTATUS[0]}
set -e
[ -s "$out/qemu.stderr" ] && sed 's/^/qemu: /' "$out/qemu.stderr" >&2

echo "---- vcan VM test summary ($kver, $(elapsed)) ----" >&2
grep -E '^(VM-RUN |VM-PYTHON=|VM-SETUP-FAILED|test result: |error: test failed|thread .* panicked|failures:$|    [a-z_0-9:]+$)' "$log" >&2 || true
marker=$(sed -n 's/^VM-TESTS-EXIT=\([0-9]*\).*/\1/p' "$log" | tail -n1)
if [ "$qemu_rc" = 124 ] || [ "$qemu_rc" = 137 ]; then
    die "the VM did not finish within ${vm_timeout}s"
elif [ -z "$marker" ]; then
    say "last console lines, kernel messages included:"
    tail -n 25 "$log" >&2
    die "no VM-TESTS-EXIT marker: the VM crashed or the init failed (qemu exit $qemu_rc; see $log)"
elif [ "$marker" != 0 ]; then
    die "tests FAILED in the VM (VM-TESTS-EXIT=$marker)"
fi
say "all vcan tests passed in the VM ($(elapsed))"
