#!/usr/bin/env bash
# Prebuild TensorRT engines with trtexec, keyed like RAMS's own cache
# (<model sha256[:16]>-<input size>-<precision>-trt<version>), for users who prefer
# building at install time over the first start.
#
#   jetson/build_engines.sh [--fp32] [--cache /var/lib/rams/trt-cache] MODEL.onnx:SIZE ...
#
# Note: ONNX Runtime's TensorRT EP reads engines it built itself from its cache
# directory; engines from trtexec are for deployments that run TensorRT directly
# or for checking that a model converts. RAMS builds its own on first load
# (with EXTEND_TIMEOUT_USEC) when the cache is empty.
set -euo pipefail
precision=fp16 cache=/var/lib/rams/trt-cache
while [ $# -gt 0 ]; do
  case "$1" in
    --fp32) precision=fp32; shift ;;
    --cache) cache=$2; shift 2 ;;
    --) shift; break ;;
    -*) echo "unknown option $1" >&2; exit 2 ;;
    *) break ;;
  esac
done
[ $# -gt 0 ] || { echo "usage: $0 [--fp32] [--cache DIR] MODEL.onnx:SIZE ..." >&2; exit 2; }
TRTEXEC=${TRTEXEC:-/usr/src/tensorrt/bin/trtexec}
[ -x "$TRTEXEC" ] || TRTEXEC=$(command -v trtexec) || { echo "trtexec not found (JetPack's tensorrt package)" >&2; exit 1; }
version=$(python3 -c "import tensorrt; print(tensorrt.__version__)" 2>/dev/null || dpkg-query -W -f='${Version}' libnvinfer-bin | cut -d- -f1)
for spec in "$@"; do
  model=${spec%:*} size=${spec##*:}
  sha=$(sha256sum "$model" | cut -c1-16)
  dir="$cache/$sha-$size-$precision-trt$version"
  mkdir -p "$dir"
  flags=(); [ $precision = fp16 ] && flags+=(--fp16)
  echo "building $dir/$(basename "$model" .onnx).engine"
  "$TRTEXEC" --onnx="$model" --saveEngine="$dir/$(basename "$model" .onnx).engine" "${flags[@]}" \
    --memPoolSize=workspace:1024 >"$dir/trtexec.log" 2>&1 || { echo "trtexec failed, see $dir/trtexec.log" >&2; exit 1; }
done
