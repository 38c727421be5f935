#!/usr/bin/env bash
# Real-SocketCAN tier: run the `vcan`-marked tests (tests/vcan) against a real
# kernel vcan interface.
#
#   tools/vcan_tier.sh [extra pytest args...]
#
# Path taken:
#   host - the host kernel has SocketCAN + vcan: use (and, as root, create) vcan0.
#   vm   - otherwise boot a throwaway virtme-ng VM (qemu, TCG) over the host's
#          filesystem with a Debian/Ubuntu distro kernel, create vcan0 inside,
#          and run the same pytest there.  The repo is a throwaway overlay in
#          the guest; only the results dir (--rwdir) is written back.
#
# Missing pieces are installed when possible (root + apt-get): qemu-system-x86,
# busybox-static, a distro kernel image, can-utils, iproute2, kmod; virtme-ng
# goes into the project's venv with pip.
#
# Exit status: pytest's (5 = no tests is a failure, as is an all-skipped run).
# When neither path is possible the script exits 3 with what is missing; it
# never turns the tier into a silent skip.  (A developer may set
# VCAN_TIER_ALLOW_SKIP=1 to get exit 0 instead; ignored when CI=true.)
#
# Environment knobs (all optional):
#   VCAN_TIER_MODE=auto|host|vm   force a path (default auto)
#   VCAN_CHANNEL=vcan0            interface name
#   VCAN_TIER_RESULTS=DIR         results dir (default <repo>/.vcan-results)
#   VCAN_TIER_KERNEL=/boot/vmlinuz-X  guest kernel (default: newest with vcan.ko)
#   VCAN_TIER_TESTS="tests/vcan/test_slcan.py"  the test files or node ids to run (paths from the
#                                 repo root, space-separated; default: tests/vcan, the whole tier)
#   VCAN_TIER_TIMEOUT=2700        seconds for the whole VM run (the tier took 15-25 min on a loaded
#                                 2-core machine without KVM: Python runs ~11x slower in the guest)
#   VCAN_TIER_MEMORY=2G  VCAN_TIER_CPUS=2
#   VCAN_TIER_KVM=0               1 = try KVM (default off: TCG always works;
#                                 /dev/kvm can exist yet hang, as on our CI)
#   VCAN_TIER_INSTALL=1           0 = never install anything
#   VCAN_TIER_VNG_SPEC=virtme-ng==1.42   pip spec for virtme-ng
#   PYTHON=<repo>/.venv/bin/python       interpreter with python-can + pytest
#   CLUTCH_BENCH_*                passed into the guest (the bench's timeouts: READY, ACK, STALL...)
set -uo pipefail

T0=$(date +%s.%N)
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd -P)
MODE=${VCAN_TIER_MODE:-auto}
CHANNEL=${VCAN_CHANNEL:-vcan0}
RESULTS=${VCAN_TIER_RESULTS:-$REPO/.vcan-results}
TIMEOUT=${VCAN_TIER_TIMEOUT:-2700}
MEMORY=${VCAN_TIER_MEMORY:-2G}
CPUS=${VCAN_TIER_CPUS:-2}
KVM=${VCAN_TIER_KVM:-0}
INSTALL=${VCAN_TIER_INSTALL:-1}
VNG_SPEC=${VCAN_TIER_VNG_SPEC:-virtme-ng==1.42}
PY=${PYTHON:-$REPO/.venv/bin/python}
CI=${CI:-}

say() { printf '[vcan-tier] %s\n' "$*"; }
elapsed() { awk -v a="$1" -v b="$2" 'BEGIN { printf "%.1f", b - a }'; }

# Neither path possible: explain, never skip silently.
give_up() {
    say "CANNOT RUN the real SocketCAN tier: $*"
    say "Needs either a kernel with vcan (modprobe vcan; run as root to create $CHANNEL),"
    say "or, to boot a VM: root + apt-get (installs qemu-system-x86 busybox-static can-utils"
    say "iproute2 kmod and a kernel image, e.g. linux-image-amd64) and pip (virtme-ng)."
    if [[ "${VCAN_TIER_ALLOW_SKIP:-0}" == 1 && "$CI" != true ]]; then
        say "VCAN_TIER_ALLOW_SKIP=1: NOT RUN, exiting 0 (this is not a pass)"
        exit 0
    fi
    exit 3
}

is_root() { [[ $(id -u) == 0 ]]; }
have() { command -v "$1" >/dev/null 2>&1; }

APT_UPDATED=0
may_apt() { [[ "$INSTALL" == 1 ]] && is_root && have apt-get; }
apt_update() {
    may_apt || return 1
    [[ $APT_UPDATED == 1 ]] && return 0
    say "apt-get update"
    DEBIAN_FRONTEND=noninteractive apt-get update -qq >>"$RESULTS/apt.log" 2>&1 || {
        say "apt-get update failed (see $RESULTS/apt.log)"; return 1; }
    APT_UPDATED=1
}
apt_install() { # apt_install pkg... ; non-zero when it may not or cannot
    apt_update || return 1
    say "apt-get install $*"
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "$@" \
        >>"$RESULTS/apt.log" 2>&1 || { say "apt-get install $* failed (see $RESULTS/apt.log)"; return 1; }
}

# ---------------------------------------------------------------- preflight
case "$(cd "$RESULTS" 2>/dev/null && pwd -P)" in
    / | "$REPO" | "${HOME:-/root}") echo "refusing to use $RESULTS as the results dir (it is wiped)" >&2; exit 3 ;;
esac
rm -rf "$RESULTS" && mkdir -p "$RESULTS" || { echo "cannot create $RESULTS" >&2; exit 3; }
if [[ ! -x "$PY" ]]; then
    give_up "no project interpreter at $PY (run 'make test-host' or create .venv first, or set PYTHON)"
fi
"$PY" -c 'import can, pytest' 2>/dev/null || give_up "$PY lacks python-can/pytest (pip install -e '.[test]')"

TEST_PATHS=()
for t in ${VCAN_TIER_TESTS:-tests/vcan}; do
    [[ -e "$REPO/${t%%::*}" ]] || { echo "VCAN_TIER_TESTS: no such test path: $t (paths from $REPO)" >&2; exit 3; }
    TEST_PATHS+=("$REPO/$t")
done
PYTEST_ARGS=(-m vcan -p no:cacheprovider -o junit_family=xunit2
             --junitxml="$RESULTS/vcan-junit.xml" -rfEs "${TEST_PATHS[@]}" "$@")

# can-utils (cansend/candump; slcand/cangw for the SLCAN test) is needed on both paths: the VM runs
# the host's binaries.
have_can_utils() { have cansend && have candump && have slcand && have cangw; }
ensure_can_utils() {
    have_can_utils && return 0
    apt_install can-utils && have_can_utils && return 0
    give_up "cansend/candump/slcand/cangw not found (apt-get install can-utils)"
}

host_socketcan() { # AF_CAN sockets work in this kernel
    "$PY" -c 'import socket; socket.socket(socket.AF_CAN, socket.SOCK_RAW, socket.CAN_RAW).close()' 2>/dev/null
}

load_vcan() { [[ -e /sys/module/vcan ]] || { is_root && have modprobe && modprobe vcan 2>/dev/null; }; }
host_vcan_ready() { # make $CHANNEL exist and be up on the host, if at all possible
    have ip || return 1
    if ! ip link show "$CHANNEL" >/dev/null 2>&1; then
        load_vcan && is_root && ip link add dev "$CHANNEL" type vcan 2>/dev/null || return 1
    fi
    if ! ip link show "$CHANNEL" 2>/dev/null | grep -q '[<,]UP[,>]'; then
        is_root && ip link set up "$CHANNEL" 2>/dev/null || return 1
    fi
    host_socketcan
}

summary() { # summary <rc> : print counts from the JUnit XML, decide the final status
    local rc=$1 counts
    counts=$("$PY" - "$RESULTS/vcan-junit.xml" <<'EOF' 2>/dev/null
import sys, xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
suites = [root] if root.tag == "testsuite" else root.findall("testsuite")
t = {k: sum(int(s.get(k, 0)) for s in suites) for k in ("tests", "failures", "errors", "skipped")}
t["passed"] = t["tests"] - t["failures"] - t["errors"] - t["skipped"]
print(" ".join(str(t[k]) for k in ("tests", "passed", "failures", "errors", "skipped")))
EOF
)
    local tests=0 passed=0 failed=0 errors=0 skipped=0
    [[ -n "$counts" ]] && read -r tests passed failed errors skipped <<<"$counts"
    if [[ $rc == 0 && $passed == 0 ]]; then
        say "pytest exited 0 but no vcan test passed (all skipped?): treating as failure"
        rc=5
    fi
    [[ $rc == 5 && $tests == 0 ]] && say "pytest collected no vcan tests (exit 5): failure"
    say "tier result: $tests tests, $passed passed, $failed failed, $errors errors, $skipped skipped; pytest exit $rc"
    say "wall time: $(elapsed "$T0" "$(date +%s.%N)") s; results in $RESULTS"
    {
        echo "path=$PATH_TAKEN"; echo "kernel=$KVER"; echo "boot_s=${BOOT_S:-}"
        echo "tests=$tests passed=$passed failed=$failed errors=$errors skipped=$skipped rc=$rc"
        echo "wall_s=$(elapsed "$T0" "$(date +%s.%N)")"
    } >"$RESULTS/summary.txt"
    exit "$rc"
}

# ---------------------------------------------------------------- host path
if [[ "$MODE" == host || "$MODE" == auto ]] && host_vcan_ready; then
    PATH_TAKEN=host KVER=$(uname -r)
    ensure_can_utils
    say "path: HOST (kernel $KVER has SocketCAN; using $CHANNEL)"
    cd "$REPO" || exit 3
    VCAN_CHANNEL="$CHANNEL" "$PY" -m pytest "${PYTEST_ARGS[@]}" 2>&1 | tee "$RESULTS/pytest.log"
    summary "${PIPESTATUS[0]}"
fi
[[ "$MODE" == host ]] && give_up "VCAN_TIER_MODE=host but the host kernel ($(uname -r)) has no usable $CHANNEL (AF_CAN/vcan missing, or not root to create it)"

# ---------------------------------------------------------------- VM path
say "host kernel $(uname -r) has no usable vcan: booting a throwaway VM (virtme-ng)"
[[ "$(uname -m)" == x86_64 ]] || give_up "VM path supports x86_64 hosts only (this is $(uname -m))"

missing=()
have qemu-system-x86_64 || missing+=(qemu-system-x86)
have busybox || [[ -x /bin/busybox-static || -x /usr/bin/busybox-static ]] || missing+=(busybox-static)
have ip || missing+=(iproute2)
have modprobe || missing+=(kmod)
have_can_utils || missing+=(can-utils)

kernel_has_vcan() { # kernel_has_vcan /boot/vmlinuz-VER
    local ver=${1#/boot/vmlinuz-}
    [[ -r "$1" && -d /lib/modules/$ver ]] &&
        { find "/lib/modules/$ver" -name 'vcan.ko*' -print -quit | grep -q . ||
          grep -qs '/vcan.ko' "/lib/modules/$ver/modules.builtin"; }
}
pick_kernel() {
    if [[ -n "${VCAN_TIER_KERNEL:-}" ]]; then echo "$VCAN_TIER_KERNEL"; return; fi
    local k
    for k in $(ls /boot/vmlinuz-* 2>/dev/null | sort -rV); do
        kernel_has_vcan "$k" && { echo "$k"; return; }
    done
}
KERNEL=$(pick_kernel)
if [[ -z "$KERNEL" ]]; then
    if apt_update; then
        # Debian: linux-image-amd64; Ubuntu: linux-image-generic (decided after apt-get update).
        if apt-cache show linux-image-amd64 >/dev/null 2>&1; then missing+=(linux-image-amd64)
        else missing+=(linux-image-generic); fi
    fi
fi
if ((${#missing[@]})); then
    apt_install "${missing[@]}" || give_up "missing: ${missing[*]} (apt-get install ${missing[*]})"
fi
[[ -n "$KERNEL" ]] || KERNEL=$(pick_kernel)
[[ -n "$KERNEL" ]] || give_up "no kernel image /boot/vmlinuz-* with a vcan module (apt-get install linux-image-amd64)"
kernel_has_vcan "$KERNEL" || give_up "$KERNEL: unreadable or no vcan module under /lib/modules"
KVER=${KERNEL#/boot/vmlinuz-}
have qemu-system-x86_64 || give_up "qemu-system-x86_64 not found (apt-get install qemu-system-x86)"

# virtme-ng: prefer the venv's copy (vng calls its sibling virtme-* commands, so
# the venv bin/ goes on PATH).
VENV_BIN=$(dirname "$PY")
# A copied or moved venv leaves a vng whose shebang points elsewhere: it must also run.
if ! "$VENV_BIN/vng" --version >/dev/null 2>&1 && ! { have vng && vng --version >/dev/null 2>&1; }; then
    if [[ "$INSTALL" == 1 ]]; then
        say "pip install $VNG_SPEC into $VENV_BIN/.."
        "$PY" -m pip install --quiet --disable-pip-version-check --force-reinstall --no-deps "$VNG_SPEC" >"$RESULTS/pip.log" 2>&1 &&
            "$PY" -m pip install --quiet --disable-pip-version-check "$VNG_SPEC" >>"$RESULTS/pip.log" 2>&1 ||
            give_up "pip install $VNG_SPEC failed (see $RESULTS/pip.log)"
    fi
fi
export PATH="$VENV_BIN:$PATH"
have vng || give_up "vng (virtme-ng) not found (pip install virtme-ng)"

# bytecode: written once on the host; the guest reads it (it can write nothing to the checkout,
# and would compile the project's modules in every process, at ten times slower Python).
"$PY" "$REPO/tools/compile_bytecode.py" >"$RESULTS/bytecode.log" 2>&1 ||
    say "note: writing the project's bytecode failed (see $RESULTS/bytecode.log); the guest will compile"

# numba: compile once on the host for a generic CPU; the guest uses the same cache entries.
NUMBA_CPU_NAME=generic "$PY" "$REPO/tools/warm_numba_cache.py" >"$RESULTS/numba-warm.log" 2>&1 ||
    say "note: warming the numba cache failed (see $RESULTS/numba-warm.log); the guest will compile"

# Guest script: lives in the results dir, which the guest sees read-write.
GUEST="$RESULTS/guest.sh"
{
    echo '#!/bin/bash'
    echo 'set -u'
    printf 'export PATH=%q\n' "$VENV_BIN:/usr/local/sbin:/usr/local/bin:/usr/sbin:/usr/bin:/sbin:/bin"
    printf 'export CI=%q VCAN_CHANNEL=%q PYTHONDONTWRITEBYTECODE=1 HOME=/tmp LANG=C.UTF-8 NUMBA_CPU_NAME=generic\n' "$CI" "$CHANNEL"
    for v in $(compgen -e | grep '^CLUTCH_BENCH_'); do printf 'export %s=%q\n' "$v" "${!v}"; done  # the bench's bounds
    printf 'CH=%q; RES=%q; REPO=%q; PY=%q\n' "$CHANNEL" "$RESULTS" "$REPO" "$PY"
    printf 'PYTEST_ARGS=('; printf ' %q' "${PYTEST_ARGS[@]}"; printf ' )\n'
    cat <<'EOF'
read -r up _ </proc/uptime
echo "VCAN-TIER-GUEST-UP kernel=$(uname -r) uptime=${up}s"
modprobe vcan || { echo "guest: modprobe vcan failed"; echo 3 >"$RES/pytest.rc"; exit 3; }
ip link show "$CH" >/dev/null 2>&1 || ip link add dev "$CH" type vcan || exit 3
ip link set "$CH" mtu 72 || exit 3   # CANFD_MTU (vcan's default, stated): the CAN FD catalogue's frames
ip link set up "$CH" || exit 3
ip -brief link show "$CH"
# the SLCAN test's kernel side (it fails, saying so, when they are missing)
for m in slcan can-gw; do modprobe "$m" || echo "guest: modprobe $m failed"; done
cd "$REPO" || exit 3
"$PY" -m pytest "${PYTEST_ARGS[@]}" 2>&1 | tee "$RES/pytest.log"
rc=${PIPESTATUS[0]}
echo "$rc" >"$RES/pytest.rc"
exit "$rc"
EOF
} >"$GUEST"
chmod +x "$GUEST"

VNG=(vng --run "$KERNEL" --user root --memory "$MEMORY" --cpus "$CPUS"
     --overlay-rwdir "$REPO" --rwdir "$RESULTS" --cwd "$REPO"
     --exec "bash $GUEST")
[[ "$KVM" == 1 ]] || VNG+=(--disable-kvm)
[[ -e /dev/kvm && "$KVM" != 1 ]] && kvmnote=" (/dev/kvm present but unused: set VCAN_TIER_KVM=1 to try it)" || kvmnote=""
say "path: VM  kernel $KVER, qemu $(qemu-system-x86_64 --version | head -1 | awk '{print $4}'), $([[ $KVM == 1 ]] && echo KVM || echo TCG)$kvmnote, $CPUS cpus, $MEMORY, timeout ${TIMEOUT}s"
PATH_TAKEN=vm
T_BOOT=$(date +%s.%N)
# stdin MUST be /dev/null (vng crashes without a usable stdin, e.g. in CI).
# The console is filtered: guest marker lines are timestamped for the boot time.
timeout --kill-after=30 "$TIMEOUT" "${VNG[@]}" </dev/null 2>&1 |
    while IFS= read -r line; do
        printf '%s\n' "$line" >>"$RESULTS/vm-console.log"
        case "$line" in
            *VCAN-TIER-GUEST-UP*) date +%s.%N >"$RESULTS/.guest-up"; printf '%s\n' "$line" ;;
            '['*[0-9]'.'[0-9]*']'*) ;;      # kernel log lines: console log only
            *) printf '%s\n' "$line" ;;
        esac
    done
vrc=${PIPESTATUS[0]}
if [[ -f "$RESULTS/.guest-up" ]]; then
    BOOT_S=$(elapsed "$T_BOOT" "$(cat "$RESULTS/.guest-up")")
    say "VM boot time (vng start to guest userspace): ${BOOT_S} s"
fi
if [[ $vrc == 124 || $vrc == 137 ]]; then
    say "VM run TIMED OUT after ${TIMEOUT}s (see $RESULTS/vm-console.log)"
    summary 124
fi
if [[ ! -f "$RESULTS/pytest.rc" ]]; then
    say "VM did not run pytest (vng exit $vrc; see $RESULTS/vm-console.log)"
    tail -n 20 "$RESULTS/vm-console.log" | sed 's/^/[vm] /'
    summary $((vrc == 0 ? 3 : vrc))
fi
prc=$(cat "$RESULTS/pytest.rc")
[[ "$prc" == "$vrc" ]] || say "note: vng exit $vrc, pytest exit $prc (using pytest's)"
summary "$prc"
