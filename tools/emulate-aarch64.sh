#!/usr/bin/env bash
# Run RAMS on aarch64 under qemu-user: an arm64 Debian 12 (bookworm) root, the
# way Raspberry Pi OS is built, plus the aarch64 wheels of
# tools/aarch64-requirements.txt, cached between runs.
#
#   tools/emulate-aarch64.sh env             build if needed, print ROOT=, SITE=, QEMU=
#   tools/emulate-aarch64.sh python ARGS...  python3.11 under qemu, PYTHONPATH=SITE:checkout
#   tools/emulate-aarch64.sh rams ARGS...    the rams command under qemu
#
# Cache: ${RAMS_AARCH64_CACHE:-${XDG_CACHE_HOME:-~/.cache}/rams-aarch64}/KEY/{root,site},
# KEY a hash of the pins, the root's package list and CACHE_FORMAT, so a change
# to any of them builds a fresh cache beside the old one (old ones stay: delete
# them by hand). A build goes to a temporary directory renamed into place when
# complete: an interrupted build is never used. Needs qemu-user-static and
# mmdebstrap (installed with apt-get when run as root) and, on a cold cache,
# deb.debian.org ($RAMS_DEBIAN_MIRROR) and PyPI.
# Exit status 3: the tools are missing and cannot be installed here.
set -euo pipefail
REPO="$(cd "$(dirname "$0")/.." && pwd)"
REQS="$REPO/tools/aarch64-requirements.txt"
# python3.11 pulls libc6, libssl3, libsqlite3, ...; libstdc++6 and libgcc-s1 are
# what the onnxruntime, OpenCV and numpy wheels link against beyond manylinux.
ROOT_PACKAGES="python3.11,libstdc++6,libgcc-s1"
CACHE_FORMAT=1  # bump when build() changes what it makes
MIRROR="${RAMS_DEBIAN_MIRROR:-http://deb.debian.org/debian}"
# Pi 5 is a Cortex-A76. qemu's default "max" CPU also offers SVE, on which
# onnxruntime's kernels run many times slower under emulation.
QEMU_CPU_MODEL="${RAMS_QEMU_CPU:-cortex-a76}"
HOST_PY="${RAMS_HOST_PYTHON:-$REPO/.venv/bin/python}"
[ -x "$HOST_PY" ] || HOST_PY=python3

die() { echo "emulate-aarch64: $*" >&2; exit "${2:-1}"; }

need_tools() {
  local missing=()
  command -v qemu-aarch64-static >/dev/null || missing+=(qemu-user-static)
  command -v mmdebstrap >/dev/null || missing+=(mmdebstrap)
  [ ${#missing[@]} = 0 ] && return 0
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "emulate-aarch64: installing ${missing[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq || die "apt-get update failed (is deb.debian.org reachable?)"
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null \
      || die "apt-get install ${missing[*]} failed"
  else
    die "missing ${missing[*]}: apt-get install ${missing[*]} (as root)" 3
  fi
}

cache_dir() {
  local key
  key=$( { cat "$REQS"; echo "$ROOT_PACKAGES $CACHE_FORMAT"; } | sha256sum | cut -c1-16)
  echo "${RAMS_AARCH64_CACHE:-${XDG_CACHE_HOME:-$HOME/.cache}/rams-aarch64}/$key"
}

build() {
  local dest="$1" tmp
  mkdir -p "$(dirname "$dest")"
  tmp=$(mktemp -d "$dest.building.XXXXXX")
  trap 'rm -rf "$tmp"' EXIT
  echo "emulate-aarch64: building arm64 bookworm root ($ROOT_PACKAGES)" >&2
  mmdebstrap --quiet --variant=extract --architectures=arm64 --include="$ROOT_PACKAGES" \
    bookworm "$tmp/root" "$MIRROR" </dev/null >&2 || die "mmdebstrap failed (is the Debian mirror $MIRROR reachable?)"
  [ -x "$tmp/root/usr/bin/python3.11" ] || die "mmdebstrap made no usr/bin/python3.11"
  echo "emulate-aarch64: installing aarch64 wheels from $REQS" >&2
  local binary_reqs="$tmp/binary-requirements.txt"
  grep -v '^sdnotify' "$REQS" > "$binary_reqs"
  "$HOST_PY" -m pip install --quiet --disable-pip-version-check --no-deps --target "$tmp/site" \
    --platform manylinux_2_28_aarch64 --platform manylinux2014_aarch64 --only-binary=:all: \
    --python-version 3.11 --implementation cp -r "$binary_reqs" >&2 \
    || die "pip could not fetch the aarch64 wheels (is PyPI reachable?)"
  "$HOST_PY" -m pip install --quiet --disable-pip-version-check --no-deps --target "$tmp/site" \
    --no-binary sdnotify --use-pep517 "$(grep '^sdnotify' "$REQS")" >&2 \
    || die "pip could not build sdnotify from source (is PyPI reachable?)"
  rm -rf "$tmp/site/bin" "$binary_reqs"  # bin: x86 console scripts pip writes for the host
  if ! mv -T "$tmp" "$dest" 2>/dev/null; then
    [ -x "$dest/root/usr/bin/python3.11" ] || die "could not move the build to $dest"
    rm -rf "$tmp"  # a concurrent build finished first: use that one
  fi
  trap - EXIT
}

ensure() {
  need_tools
  DIR=$(cache_dir)
  [ -x "$DIR/root/usr/bin/python3.11" ] && [ -d "$DIR/site/onnxruntime" ] || build "$DIR"
  ROOT="$DIR/root" SITE="$DIR/site"
}

run_python() {
  ensure
  PYTHONPATH="$SITE:$REPO" PYTHONNOUSERSITE=1 \
    exec qemu-aarch64-static -cpu "$QEMU_CPU_MODEL" -L "$ROOT" "$ROOT/usr/bin/python3.11" "$@"
}

case "${1:-}" in
  env) ensure; printf 'ROOT=%s\nSITE=%s\nQEMU=%s\nQEMU_CPU=%s\n' "$ROOT" "$SITE" \
         "$(command -v qemu-aarch64-static)" "$QEMU_CPU_MODEL" ;;
  python) shift; run_python "$@" ;;
  rams) shift; run_python -m rams_daemon "$@" ;;
  *) sed -n '2,17p' "$0" | sed 's/^# \{0,1\}//' >&2; exit 2 ;;
esac
