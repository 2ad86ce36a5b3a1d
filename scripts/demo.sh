#!/usr/bin/env bash
# Set up (scripts/setup.sh), then run the whole pipeline on the built-in synthetic demo scene.
# Extra arguments go to `fusion run`, e.g. `bash scripts/demo.sh --force`.
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
bash scripts/setup.sh
out=runs/demo
.venv/bin/fusion run configs/demo.yaml --out "$out" "$@"
echo
echo "Demo finished. Outputs are in $out/:"
echo "  manifest (times, memory, transforms, metrics): $out/manifest.json"
echo "  resolved config:                               $out/config.resolved.yaml"
if [ -f "$out/report/report.html" ]; then
  echo "  report (open in a browser):                    $out/report/report.html"
fi
