#!/usr/bin/env bash
# Does the FMU binary built here load on an older Linux (older glibc)?
#
# Builds (once) a minimal Debian chroot of an older release, compiles the project's plain C FMI host
# (tests/c_host/fmi2_host.c) inside it with the chroot's own gcc and glibc, and runs that host on
# every FMU in fmus/build/ with a scrubbed environment (env -i HOME=/root): no LD_PRELOAD, no
# PYTHONHOME, no PATH. For each FMU it prints what the binary needs (NEEDED libraries, highest
# GLIBC_/GLIBCXX_ symbol version) and what the host said.
#
# Without a Python 3.11 in the chroot, the expected result on a good binary is: dlopen succeeds
# (the host uses RTLD_NOW, so every symbol resolved) and fmi2Instantiate returns NULL after ONE
# logger message "no usable Python 3.11 found; tried: ...", host exit code 2. With --python the
# script also builds CPython 3.11 from Debian's python3.11 source package inside the chroot
# (slow: 10-25 min on 2 busy cores, once; reused afterwards) and runs every FMU twice more: with
# WMR_FMU_PYTHON naming it, and with nothing set but python3.11 linked into /usr/local/bin (the
# runtime must find it by itself); both print output rows (host exit 0) and must agree.
#
# usage:  sudo benchmarks/old_glibc_check.sh ROOT_DIR [--suite SUITE] [--mirror URL] [--python]
#   ROOT_DIR   where the chroot lives (created by debootstrap when it has no /etc/debian_version)
#   --suite    Debian release to bootstrap (default bullseye: glibc 2.31, gcc 10)
#   --mirror   Debian mirror (default: the first http(s) URI in the host's apt sources)
#   --python   also build CPython 3.11 in the chroot and run the FMUs for real
# Environment: FMU_DIR (default <repo>/fmus/build), STEPS (default 5), STEP (default 0.05).
#
# Idempotent: an existing chroot, host binary or Python build is reused; the unzipped FMUs are
# refreshed on every run. Needs root (debootstrap, chroot, mount) and network access to a Debian
# mirror on the first run. Not part of CI (it downloads a few hundred MB).
# Exit status: 0 if every FMU's binary loaded in the chroot (and, with --python, ran), 1 otherwise.
set -euo pipefail

usage() { sed -n '/^# usage:/,/^# Exit status/p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 1; }

ROOT=""
SUITE=bullseye
MIRROR=""
WITH_PYTHON=0
while [ $# -gt 0 ]; do
    case "$1" in
        --suite) SUITE=${2:?}; shift 2 ;;
        --mirror) MIRROR=${2:?}; shift 2 ;;
        --python) WITH_PYTHON=1; shift ;;
        -h|--help) usage ;;
        -*) echo "old_glibc_check: unknown option $1" >&2; usage ;;
        *) [ -z "$ROOT" ] || usage; ROOT=$1; shift ;;
    esac
done
[ -n "$ROOT" ] || usage
[ "$(id -u)" = 0 ] || { echo "old_glibc_check: needs root (debootstrap, chroot, mount)" >&2; exit 1; }

for tool in unzip readelf objdump python3 chroot timeout; do
    command -v "$tool" >/dev/null || { echo "old_glibc_check: needs $tool on this machine" >&2; exit 1; }
done
REPO=$(cd "$(dirname "$0")/.." && pwd)
FMU_DIR=${FMU_DIR:-$REPO/fmus/build}
STEPS=${STEPS:-5}
STEP=${STEP:-0.05}
ROOT=$(mkdir -p "$ROOT" && cd "$ROOT" && pwd)
shopt -s nullglob
FMUS=("$FMU_DIR"/*.fmu)
[ ${#FMUS[@]} -gt 0 ] || { echo "old_glibc_check: no FMUs in $FMU_DIR (run: wmr-fmu build)" >&2; exit 1; }

# Run a command in the chroot with nothing of our environment but a PATH for the tools.
in_root() { chroot "$ROOT" /usr/bin/env -i HOME=/root PATH=/usr/sbin:/usr/bin:/sbin:/bin "$@"; }

# ---- 1. the chroot -----------------------------------------------------------------------------
if [ -z "$MIRROR" ]; then
    # The mirror the host's apt already uses (deb822 "URIs:" or one-line "deb URL suite").
    MIRROR=$({ cat /etc/apt/sources.list /etc/apt/sources.list.d/*.list /etc/apt/sources.list.d/*.sources \
                 2>/dev/null || true; } | grep -v '^\s*#' | grep -oE 'https?://[^ ]*/debian/?( |$)' \
                 | sed -n 1p | tr -d ' ' || true)
fi
need_mirror() {
    [ -n "$MIRROR" ] || { echo "old_glibc_check: no Debian mirror in the apt sources; pass --mirror" >&2; exit 1; }
}
if [ ! -f "$ROOT/etc/debian_version" ]; then
    need_mirror
    command -v debootstrap >/dev/null || apt-get install -y -q debootstrap
    echo "== debootstrap $SUITE from $MIRROR into $ROOT"
    start=$SECONDS
    debootstrap --variant=minbase --include=gcc,libc6-dev "$SUITE" "$ROOT" "$MIRROR"
    echo "   done in $((SECONDS - start)) s"
fi
# /proc for the runtime's child processes (it asks a python3.X for its home); undone on exit.
if ! mountpoint -q "$ROOT/proc"; then
    mount -t proc proc "$ROOT/proc"
    trap 'umount "$ROOT/proc"' EXIT
fi
GLIBC="glibc $(in_root ldd --version | awk 'NR == 1 {print $NF}')"
echo "== chroot $ROOT: Debian $(cat "$ROOT/etc/debian_version"), $GLIBC, $(in_root gcc --version | sed -n 1p)"

# ---- 2. the C host, built with the chroot's gcc against its glibc --------------------------------
mkdir -p "$ROOT/wmr"
if ! cmp -s "$REPO/tests/c_host/fmi2_host.c" "$ROOT/wmr/fmi2_host.c" || [ ! -x "$ROOT/wmr/fmi2_host" ]; then
    cp "$REPO/tests/c_host/fmi2_host.c" "$ROOT/wmr/fmi2_host.c"
    in_root gcc -O2 -Wall -o /wmr/fmi2_host /wmr/fmi2_host.c -ldl
fi

# ---- 3. optional: CPython 3.11 from Debian's source package, built in the chroot -----------------
PY_PREFIX=/opt/python3.11
if [ "$WITH_PYTHON" = 1 ] && [ ! -x "$ROOT$PY_PREFIX/bin/python3.11" ]; then
    echo "== building CPython 3.11 in the chroot (Debian source package python3.11, bookworm)"
    start=$SECONDS
    need_mirror
    echo "deb-src $MIRROR bookworm main" > "$ROOT/etc/apt/sources.list.d/wmr-python-src.list"
    cp /etc/resolv.conf "$ROOT/etc/resolv.conf" 2>/dev/null || true
    in_root sh -ec '
        export DEBIAN_FRONTEND=noninteractive
        apt-get update -q
        apt-get install -y -q --no-install-recommends make zlib1g-dev xz-utils
        mkdir -p /src && cd /src
        ls python3.11_*.orig.tar.* >/dev/null 2>&1 || apt-get source --download-only python3.11
        rm -rf Python-3.11.*/ && tar xf python3.11_*.orig.tar.*
        cd Python-3.11.*/
        ./configure -q --prefix='"$PY_PREFIX"' --enable-shared --without-ensurepip \
            LDFLAGS=-Wl,-rpath='"$PY_PREFIX"'/lib
        make -s -j"$(nproc)"
        make -s altinstall'
    echo "   done in $((SECONDS - start)) s: $(in_root $PY_PREFIX/bin/python3.11 -VV)"
fi

# ---- 4. every FMU, with a scrubbed environment -----------------------------------------------------
# Facts of an unzipped FMU: modelIdentifier, GUID and the value references of its Real outputs.
fmu_facts() {
    python3 - "$1" <<'EOF'
import sys
import xml.etree.ElementTree as ET
root = ET.parse(sys.argv[1]).getroot()
outputs = [v.get("valueReference") for v in root.iter("ScalarVariable")
           if v.get("causality") == "output" and v.find("Real") is not None]
print(root.find("CoSimulation").get("modelIdentifier"), root.get("guid"), ",".join(outputs))
EOF
}

# What a binary needs: NEEDED libraries and the highest GLIBC_/GLIBCXX_ version of its symbols.
binary_needs() {
    local needed glibc glibcxx
    needed=$(readelf -d "$1" | sed -n 's/.*Shared library: \[\(.*\)\]/\1/p' | paste -sd' ')
    glibc=$(objdump -T "$1" | grep -oE 'GLIBC_[0-9.]+' | sort -uV | tail -1)
    glibcxx=$(objdump -T "$1" | grep -oE 'GLIBCXX_[0-9.]+' | sort -uV | tail -1)
    echo "needs [$needed], max ${glibc:-no GLIBC_}, ${glibcxx:-no GLIBCXX_}"
}

# Run the host once; print its exit code, its stderr and the first rows of its stdout.
run_host() {  # run_host LABEL EXTRA_ENV... -- HOST_ARGS...
    local label=$1; shift
    local extra=()
    while [ "$1" != -- ]; do extra+=("$1"); shift; done; shift
    local out err rc
    out=$(mktemp); err=$(mktemp)
    set +e
    timeout 120 chroot "$ROOT" /usr/bin/env -i HOME=/root "${extra[@]}" /wmr/fmi2_host "$@" >"$out" 2>"$err"
    rc=$?
    set -e
    echo "   [$label] exit $rc"
    sed 's/^/     stderr: /' "$err"
    head -3 "$out" | sed 's/^/     row:    /'
    [ "$(wc -l <"$out")" -le 3 ] || echo "     ...     ($(wc -l <"$out") rows)"
    HOST_RC=$rc
    HOST_ERR=$(cat "$err")
    HOST_OUT=$(cat "$out")
    rm -f "$out" "$err"
}

failures=0
for fmu in "${FMUS[@]}"; do
    name=$(basename "$fmu" .fmu)
    dir=/wmr/fmus/$name
    rm -rf "${ROOT:?}$dir" && mkdir -p "$ROOT$dir" && unzip -qo "$fmu" -d "$ROOT$dir"
    read -r model guid outputs < <(fmu_facts "$ROOT$dir/modelDescription.xml")
    binary=$dir/binaries/linux64/$model.so
    echo "== $name: $(binary_needs "$ROOT$binary")"
    for other in "$ROOT$dir"/binaries/linux64/*.so; do  # e.g. an old FMU's pythonfmu-export.so
        [ "$other" = "$ROOT$binary" ] || echo "   beside it, $(basename "$other"): $(binary_needs "$other")"
    done
    args=("$binary" "file://$dir/resources" "$guid" 0 "$STEP" "$STEPS" "out=$outputs")

    # a) nothing set and no python3.11 where the runtime looks (PATH defaults, library folders)
    run_host "nothing set, no Python 3.11 to find" -- "${args[@]}"
    if grep -q 'dlopen failed' <<<"$HOST_ERR"; then
        echo "   FAIL: the binary does not load on $GLIBC"; failures=$((failures + 1)); continue
    elif [ "$HOST_RC" = 2 ] && [ "$(grep -c 'no usable Python' <<<"$HOST_ERR")" = 1 ]; then
        echo "   OK: loaded (all symbols resolved); fmi2Instantiate refused cleanly without a Python"
    else
        echo "   FAIL: expected exit 2 and one 'no usable Python' message"; failures=$((failures + 1))
    fi
    [ -x "$ROOT$PY_PREFIX/bin/python3.11" ] || continue

    # b) the override names the chroot's Python
    run_host "WMR_FMU_PYTHON=$PY_PREFIX/bin/python3.11" WMR_FMU_PYTHON=$PY_PREFIX/bin/python3.11 \
        -- "${args[@]}"
    override_rows=$HOST_OUT
    if [ "$HOST_RC" = 0 ]; then echo "   OK: ran on $GLIBC"
    else echo "   FAIL: did not run with the chroot's Python"; failures=$((failures + 1)); fi

    # c) nothing set, python3.11 on the default PATH (/usr/local/bin): the runtime finds it itself
    ln -sfn "$PY_PREFIX/bin/python3.11" "$ROOT/usr/local/bin/python3.11"
    run_host "nothing set, python3.11 in /usr/local/bin" -- "${args[@]}"
    rm -f "$ROOT/usr/local/bin/python3.11"
    if [ "$HOST_RC" = 0 ] && [ "$HOST_OUT" = "$override_rows" ]; then
        echo "   OK: found its Python by itself; rows equal to b)"
    else echo "   FAIL: discovery run failed or differs from b)"; failures=$((failures + 1)); fi
done

echo "== ${#FMUS[@]} FMUs, $failures failures ($GLIBC)"
[ "$failures" = 0 ]
