#!/usr/bin/env bash
# Run a command where real vcan0, vcan1 and vcan2 exist (vcan2: the emulator's side of the fault gateway), and return its exit status and output.
#
#   vcan-setup/vcan-vm.sh COMMAND [ARGS…]
#
# Where the host kernel has vcan (a developer's laptop, a bench PC), the interfaces are created
# with create-vcan.sh and the command runs here. Where it has no CAN at all (CONFIG_CAN unset,
# as on this project's CI machines), the command runs inside a User-mode Linux guest (Debian's
# `user-mode-linux`, whose kernel has CAN, CAN_RAW and VCAN as modules): the host's root is the
# guest's, read-only, with /tmp, the current directory, $TMPDIR, $CARGO_TARGET_DIR and the
# folders in $CMOR_VM_WRITABLE (colon-separated) writable through to the host, so the working
# tree and its build outputs are visible as they are. The guest gets one CPU, pinned (unpinned, every
# guest syscall costs ~8× more). See ../shared/design/vcan-vm.md.
#
# The packages it needs (user-mode-linux kmod iproute2 can-utils) are installed from Debian's
# archive when missing (as root, or with sudo). Environment: CMOR_VM_DIR (work folder, default
# $TMPDIR/cmor-vcan-vm), CMOR_VM_MEM (guest memory, default 1G), CMOR_VM_CPU (host CPU to pin).
set -euo pipefail

if [ $# -eq 0 ]; then
    sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//' >&2
    exit 2
fi
here="$(cd "$(dirname "$0")" && pwd)"

host_has_vcan() {
    [ -d /sys/module/vcan ] || modprobe vcan 2>/dev/null
}

if host_has_vcan; then
    sudo=""
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    $sudo "$here/create-vcan.sh" vcan0 vcan1 vcan2 >&2
    exec "$@"
fi

# --- no CAN on the host: a UML guest -------------------------------------------------------
packages=(user-mode-linux kmod iproute2 can-utils)
missing=()
for package in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$package" 2>/dev/null | grep -q "install ok installed" || missing+=("$package")
done
if [ ${#missing[@]} -gt 0 ]; then
    sudo=""
    [ "$(id -u)" -eq 0 ] || sudo="sudo"
    echo "vcan-vm: installing ${missing[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    $sudo apt-get install -y -q "${missing[@]}" >&2 ||
        { $sudo apt-get update -q >&2 && $sudo apt-get install -y -q "${missing[@]}" >&2; }
fi

uml_kernel=/usr/bin/linux.uml
module_version="$(ls /usr/lib/uml/modules | sort -V | tail -1)"
work="${CMOR_VM_DIR:-${TMPDIR:-/tmp}/cmor-vcan-vm}"
mkdir -p "$work"
work="$(cd "$work" && pwd)"
run_id="run-$$"
run_dir="$work/$run_id"
rm -rf "$run_dir"
mkdir -p "$run_dir"

# modprobe -d wants <dir>/lib/modules/<version>; the host has no /lib/modules for UML.
modules_root="$work/modules"
mkdir -p "$modules_root/lib/modules"
ln -sfn "/usr/lib/uml/modules/$module_version" "$modules_root/lib/modules/$module_version"

# The command, quoted, and the environment it runs with.
{
    printf 'cd %q\n' "$PWD"
    while IFS='=' read -r name value; do
        case "$name" in
            PATH | HOME | USER | LANG | RUST_LOG | RUST_BACKTRACE | CARGO_* | CMOR_* | TMPDIR) printf 'export %s=%q\n' "$name" "$value" ;;
        esac
    done < <(env)
    printf 'export CMOR_IN_VCAN_VM=1\n'
    printf '%q ' "$@"
    printf '\n'
} > "$run_dir/command.sh"

# The root is read-only in the guest; these are writable through to the host.
writable_dirs=(/tmp "$PWD" "$work")
[ -n "${TMPDIR:-}" ] && [ -d "$TMPDIR" ] && writable_dirs+=("$TMPDIR")
[ -d "${CARGO_TARGET_DIR:-}" ] && writable_dirs+=("$CARGO_TARGET_DIR")
IFS=':' read -r -a extra_writable <<< "${CMOR_VM_WRITABLE:-}"
for dir in "${extra_writable[@]}"; do
    [ -d "$dir" ] && writable_dirs+=("$(cd "$dir" && pwd)")
done

cat > "$run_dir/init.sh" <<INIT
#!/bin/sh
# PID 1 of the guest: mounts, CAN modules, vcan0/vcan1/vcan2, loopback, the command, power off.
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t tmpfs tmpfs /dev/shm 2>/dev/null
$(for dir in "${writable_dirs[@]}"; do printf 'mount -t hostfs none %q -o %q\n' "$dir" "$dir"; done)
status=0
for module in can can-raw can-bcm can-gw vcan; do
    modprobe -d "$modules_root" "\$module" || status=\$?
done
for name in vcan0 vcan1 vcan2; do
    ip link add dev "\$name" type vcan && ip link set up "\$name" || status=\$?
done
# Loopback, for what joins the buses over TCP on 127.0.0.1 (can-hub's socketcand clients).
ip link set up lo || status=\$?
if [ "\$status" -eq 0 ]; then
    sh "$run_dir/command.sh" > "$run_dir/stdout" 2> "$run_dir/stderr"
    status=\$?
else
    echo "vcan-vm: could not set up CAN in the guest" > "$run_dir/stderr"
fi
echo "\$status" > "$run_dir/status"
sync
echo o > /proc/sysrq-trigger
sleep 60
INIT
chmod +x "$run_dir/init.sh"

cpu="${CMOR_VM_CPU:-$(($(nproc) - 1))}"
preload=""
# CPUs with AMX have an XSTATE register set larger than UML's buffer: every boot dies in
# "ptrace set fp regs failed" without the shim (vcan-vm.md).
if grep -qw amx_tile /proc/cpuinfo; then
    shim="$work/ptrace-xstate-shim.so"
    if [ ! -f "$shim" ] || [ "$here/uml/ptrace_xstate_shim.c" -nt "$shim" ]; then
        gcc -O2 -shared -fPIC -o "$shim" "$here/uml/ptrace_xstate_shim.c" -ldl
    fi
    preload="$shim"
fi

console="$run_dir/console.log"
set +e
TMPDIR="$work" LD_PRELOAD="$preload" taskset -c "$cpu" "$uml_kernel" \
    mem="${CMOR_VM_MEM:-1G}" rootfstype=hostfs rootflags=/ ro init="$run_dir/init.sh" \
    umid="cmor-$$" uml_dir="$work" con=null con0=null,fd:1 ssl=null > "$console" 2>&1 < /dev/null
uml_status=$?
set -e

[ -f "$run_dir/stdout" ] && cat "$run_dir/stdout"
[ -f "$run_dir/stderr" ] && cat "$run_dir/stderr" >&2
if [ ! -f "$run_dir/status" ]; then
    echo "vcan-vm: the guest ended (exit $uml_status) before the command did; its console:" >&2
    tail -40 "$console" >&2
    exit 125
fi
status="$(cat "$run_dir/status")"
rm -rf "$run_dir"
exit "$status"
