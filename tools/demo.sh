#!/usr/bin/env bash
# The README's run command: set up, then run the daemon end to end on the demo
# clip with the dev models for a bounded time, writing MCAP under ./demo-out.
#   tools/demo.sh [SECONDS]        (default 30; assets from $RAMS_ASSETS or ../shared)
set -euo pipefail
cd "$(dirname "$0")/.."
bash tools/bootstrap.sh
ASSETS=${RAMS_ASSETS:-$(cd .. && pwd)/shared}
OUT=$PWD/demo-out
for f in models/yolov8n-320.onnx models/yolov8n-416.onnx models/yolov8n-640.onnx media/vtest.avi; do
  [ -f "$ASSETS/$f" ] || { echo "demo: $ASSETS/$f not found (set RAMS_ASSETS)" >&2; exit 66; }
done
exec .venv/bin/rams run --config etc/rams.toml \
  --source "file:$ASSETS/media/vtest.avi" --record-dir "$OUT/recordings" \
  --duration "${1:-30}" \
  --set "models.nano.path=\"$ASSETS/models/yolov8n-320.onnx\"" \
  --set "models.small.path=\"$ASSETS/models/yolov8n-416.onnx\"" \
  --set "models.medium.path=\"$ASSETS/models/yolov8n-640.onnx\"" \
  --set "calibration.state_file=\"$OUT/state/calibration.json\"" \
  --set "daemon.runtime_dir=\"$OUT/run\"" \
  --set 'logging.format="console"'
