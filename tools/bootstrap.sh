#!/usr/bin/env bash
# Set up this checkout: system packages (GStreamer, python3-gi, systemd tools, node_exporter),
# then .venv from Debian's python3 with --system-site-packages (so `gi` is
# importable), then RAMS itself with its cpu and test extras. Safe to re-run.
set -euo pipefail
cd "$(dirname "$0")/.."

PKGS=(python3 python3-venv python3-gi gir1.2-gstreamer-1.0 gir1.2-gst-plugins-base-1.0
      gstreamer1.0-plugins-base gstreamer1.0-plugins-good gstreamer1.0-tools
      systemd dbus util-linux prometheus-node-exporter)
missing=()
for p in "${PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "bootstrap: installing ${missing[*]}" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  else
    echo "bootstrap: missing system packages: ${missing[*]} (run as root to install)" >&2
  fi
fi

PY=/usr/bin/python3
if [ ! -x .venv/bin/python ] || ! .venv/bin/python -c "import sys; sys.exit(0 if sys.base_prefix == '/usr' else 1)"; then
  rm -rf .venv
  "$PY" -m venv --system-site-packages .venv
fi
.venv/bin/python -m pip install -q --disable-pip-version-check -e ".[cpu,test]"
# the npm client the live view's tests run (@foxglove/ws-protocol, pinned in tests/node)
if command -v npm >/dev/null; then
  npm ci --prefix tests/node --silent --no-audit --no-fund
fi
echo "bootstrap: ready ($(.venv/bin/rams version))" >&2
