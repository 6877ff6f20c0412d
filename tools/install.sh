#!/usr/bin/env bash
# Install RAMS as a systemd service.
#
#   sudo tools/install.sh [--platform generic|raspi|jetson] [--prefix /opt/rams]
#                         [--sysconfdir /etc] [--unitdir /etc/systemd/system] [--bindir /usr/local/bin]
#                         [--statedir /var/lib/rams] [--models DIR] [--system-packages]
#                         [--ort-wheel onnxruntime_gpu-*.whl]
#   sudo tools/install.sh --uninstall [--purge]        (recordings are kept unless --purge)
#
# DESTDIR=/scratch/root installs into a staging root (paths inside files stay
# the final ones: unit, scripts' shebangs, compiled modules). The service runs
# as a DynamicUser: no account is created. ONNX Runtime: the CPU wheel
# (onnxruntime), or with --ort-wheel the GPU wheel given (Jetson Zoo) instead:
# never both, which loses the CUDA provider.
# --prefix and --statedir must be absolute, dedicated directories whose last
# component is "rams"; --uninstall refuses any path that is not (or that leaves
# DESTDIR, or that holds the recordings it promises to keep).
set -euo pipefail
repo=$(cd "$(dirname "$0")/.." && pwd)
platform=generic prefix=/opt/rams sysconfdir=/etc unitdir=/etc/systemd/system statedir=/var/lib/rams
bindir=/usr/local/bin  # where the `rams` link goes, so the command is on PATH
models="" system_packages=0 uninstall=0 purge=0 ort_wheel=""
while [ $# -gt 0 ]; do
  case "$1" in
    --platform) platform=$2; shift 2 ;;
    --prefix) prefix=$2; shift 2 ;;
    --sysconfdir) sysconfdir=$2; shift 2 ;;
    --unitdir) unitdir=$2; shift 2 ;;
    --bindir) bindir=$2; shift 2 ;;
    --statedir) statedir=$2; shift 2 ;;
    --models) models=$2; shift 2 ;;
    --ort-wheel) ort_wheel=$2; shift 2 ;;
    --system-packages) system_packages=1; shift ;;
    --uninstall) uninstall=1; shift ;;
    --purge) purge=1; shift ;;
    -h|--help) sed -n '2,17p' "$0"; exit 0 ;;
    *) echo "install.sh: unknown option $1" >&2; exit 2 ;;
  esac
done
D=${DESTDIR:-}

die() { echo "install.sh: $*" >&2; exit 2; }

# Paths are resolved (.., symlinks) before anything is removed: rm -rf gets only
# what these checks passed, never a path built from unchecked text.
root=$(realpath -m -- "${D:-/}")

staged() {  # OPTION PATH: the resolved DESTDIR+PATH; refused unless absolute and strictly inside DESTDIR
  local full
  case $2 in /*) ;; *) die "$1 '$2' must be an absolute path" ;; esac
  full=$(realpath -m -- "$D$2")
  if [ "$root" != / ]; then
    case $full in "$root"/?*) ;; *) die "$1 $2 resolves to $full, which is not inside DESTDIR $root" ;; esac
  fi
  printf '%s\n' "$full"
}

dedicated() {  # OPTION PATH: as staged, and a RAMS directory (last component "rams": never /, /usr, /var/lib ...)
  local full
  full=$(staged "$1" "$2") || exit
  [ "$(basename -- "$full")" = rams ] || die "$1 $2 is not a dedicated RAMS directory (its last component must be 'rams')"
  printf '%s\n' "$full"
}

under() { case $2 in "$1"|"$1"/*) return 0 ;; esac; return 1; }  # DIR PATH: PATH is DIR or below it

if [ $uninstall = 1 ]; then
  p=$(dedicated --prefix "$prefix") || exit
  unit=$(staged --unitdir "$unitdir") || exit
  unit=$unit/rams.service
  conf=$(staged --sysconfdir "$sysconfdir") || exit
  conf=$conf/rams.toml
  state=$(realpath -m -- "$D$statedir")
  [ $purge = 0 ] || state=$(dedicated --statedir "$statedir") || exit
  if [ -e "$p" ] && [ ! -e "$p/venv/bin/rams" ] && [ ! -d "$p/share/rams" ]; then
    die "--prefix $prefix ($p) does not look like a RAMS installation (no venv/bin/rams, no share/rams); remove it by hand"
  fi
  if [ $purge = 0 ] && { under "$p" "$state" || under "$p" "$conf"; }; then
    die "--prefix $prefix holds $statedir or $sysconfdir/rams.toml, which --uninstall keeps; use --purge to remove them too"
  fi
  if [ -z "$D" ] && command -v systemctl >/dev/null && [ -d /run/systemd/system ]; then
    systemctl disable --now rams.service 2>/dev/null || true
  fi
  link=$D$bindir/rams
  if [ -L "$link" ] && [ "$(readlink -- "$link")" = "$prefix/venv/bin/rams" ]; then
    rm -f -- "$link"  # only our own link: a `rams` of something else stays
  fi
  rm -rf -- "$p" "$unit"
  if [ $purge = 1 ]; then
    rm -rf -- "$state" "$conf"
    echo "removed RAMS, its configuration and every recording under $statedir"
  else
    echo "removed RAMS; kept $sysconfdir/rams.toml and recordings in $statedir/recordings (--purge removes them)"
  fi
  exit 0
fi

dedicated --prefix "$prefix" >/dev/null || exit  # what --uninstall would refuse, install refuses too
dedicated --statedir "$statedir" >/dev/null || exit
staged --sysconfdir "$sysconfdir" >/dev/null || exit
staged --unitdir "$unitdir" >/dev/null || exit
if [ -n "$ort_wheel" ]; then
  case $(basename -- "$ort_wheel") in onnxruntime_gpu-*.whl) ;; *) die "--ort-wheel $ort_wheel: expected an onnxruntime_gpu-*.whl file" ;; esac
  [ -f "$ort_wheel" ] || die "--ort-wheel $ort_wheel: no such file"
  ort_wheel=$(realpath -- "$ort_wheel")
fi

case "$platform" in
  generic) overlay=$repo/etc/rams.toml; site="--system-site-packages"
           pkgs="python3 python3-venv python3-gi gir1.2-gstreamer-1.0 gir1.2-gst-plugins-base-1.0 gstreamer1.0-plugins-base gstreamer1.0-plugins-good" ;;
  raspi)   overlay=$repo/raspi/rams.toml; site="--system-site-packages"
           pkgs="python3 python3-venv python3-gi gir1.2-gstreamer-1.0 gir1.2-gst-plugins-base-1.0 gstreamer1.0-plugins-base gstreamer1.0-plugins-good gstreamer1.0-libcamera libcamera-ipa libraspberrypi-bin" ;;
  jetson)  overlay=$repo/jetson/rams.toml; site="--system-site-packages"  # TensorRT and gi live in the system Python
           pkgs="python3 python3-venv python3-gi gir1.2-gstreamer-1.0 gir1.2-gst-plugins-base-1.0 gstreamer1.0-plugins-base gstreamer1.0-plugins-good python3-libnvinfer" ;;
  *) echo "install.sh: --platform must be generic, raspi or jetson" >&2; exit 2 ;;
esac

if [ $system_packages = 1 ]; then
  echo "installing system packages: $pkgs"
  apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq $pkgs
fi

echo "creating $prefix/venv ($platform)"
mkdir -p "$D$prefix"
/usr/bin/python3 -m venv $site "$D$prefix/venv"
py=$D$prefix/venv/bin/python
pip_install() { "$py" -m pip install -q --disable-pip-version-check ${D:+--no-compile} ${RAMS_PIP_ARGS:-} "$@"; }
if [ -n "$ort_wheel" ]; then  # the GPU wheel instead of the CPU one: both installed lose the CUDA provider
  "$py" -m pip uninstall -y -q onnxruntime 2>/dev/null || true
  pip_install "$ort_wheel" "$repo"
elif [ "$platform" = jetson ] && "$py" -c "import onnxruntime" 2>/dev/null; then
  echo "using the onnxruntime already there (JetPack's, or an earlier --ort-wheel)"
  pip_install "$repo"
else
  [ "$platform" != jetson ] || echo "install.sh: warning: no --ort-wheel given: CPU-only onnxruntime (see jetson/README.md)" >&2
  pip_install "$repo[cpu]"
fi
if "$py" -m pip show -q onnxruntime >/dev/null 2>&1 && "$py" -m pip show -q onnxruntime-gpu >/dev/null 2>&1; then
  die "both onnxruntime and onnxruntime-gpu are in $prefix/venv; pip uninstall onnxruntime there, then reinstall the GPU wheel"
fi
if [ -n "$D" ]; then  # scripts and compiled modules name the final prefix, not the staging root
  "$py" - "$D$prefix/venv" "$D" <<'PY'
import compileall, os, sys
venv, root = sys.argv[1], sys.argv[2].rstrip("/")
bindir = os.path.join(venv, "bin")
for name in os.listdir(bindir):
    path = os.path.join(bindir, name)
    if os.path.islink(path) or not os.path.isfile(path):
        continue
    with open(path, "rb") as fh:
        data = fh.read()
    if b"\0" not in data[:4096] and venv.encode() in data:
        with open(path, "wb") as fh:
            fh.write(data.replace(venv.encode(), venv[len(root):].encode()))
with open(os.path.join(venv, "pyvenv.cfg")) as fh:
    cfg = fh.read()
with open(os.path.join(venv, "pyvenv.cfg"), "w") as fh:
    fh.write(cfg.replace(venv, venv[len(root):]))
# as pip does, a module that does not compile is left to compile at import
compileall.compile_dir(os.path.join(venv, "lib"), quiet=2, stripdir=root, workers=0, force=True)
PY
fi

install -d "$D$unitdir" "$D$sysconfdir" "$D$prefix/share/rams" "$D$prefix/share/doc/rams" "$D$statedir/models"
sed -e "s#/opt/rams/venv/bin/rams#$prefix/venv/bin/rams#g" \
    -e "s#--config /etc/rams.toml#--config $sysconfdir/rams.toml#; s#RAMS_CONFIG=/etc/rams.toml#RAMS_CONFIG=$sysconfdir/rams.toml#" \
    -e "s#file:///opt/rams/share/doc#file://$prefix/share/doc#" \
    "$repo/systemd/rams.service" > "$D$unitdir/rams.service"
chmod 644 "$D$unitdir/rams.service"
install -m 644 "$repo/etc/rams.toml" "$D$prefix/share/rams/rams.toml.example"
install -m 644 "$repo/README.md" "$repo/docs/"*.md "$D$prefix/share/doc/rams/"
if [ -e "$D$sysconfdir/rams.toml" ]; then
  echo "keeping existing $sysconfdir/rams.toml (the $platform defaults are in $prefix/share/rams/)"
  install -m 644 "$overlay" "$D$prefix/share/rams/rams.toml.$platform"
else
  install -m 644 "$overlay" "$D$sysconfdir/rams.toml"
fi
models_note="put the tier models in $statedir/models (names in $sysconfdir/rams.toml)"
if [ -n "$models" ]; then
  install -m 644 "$models"/*.onnx "$D$statedir/models/"
  models_note="$(cd "$models" && ls -- *.onnx | wc -l) model(s) from $models copied into $statedir/models"
fi
install -d "$D$bindir"
ln -sfn "$prefix/venv/bin/rams" "$D$bindir/rams"  # the final path, also under DESTDIR
# the models may come later (and under DESTDIR the configured paths are not there yet)
"$py" -m rams_daemon check-config --no-models "$D$sysconfdir/rams.toml" >/dev/null

cat <<TXT
RAMS installed for $platform.
  models:      $models_note
  command:     $bindir/rams -> $prefix/venv/bin/rams
  config:      $sysconfdir/rams.toml   (check: rams check-config)
  start:       systemctl daemon-reload && systemctl enable --now rams
  state:       rams status      logs: journalctl -u rams
  recordings:  $statedir/recordings   (rams recover PATH fixes files left by a crash)
TXT
