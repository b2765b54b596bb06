#!/usr/bin/env bash
# Copies what evaluation needs out of a finished run directory into a model directory (models/,
# models/README.md): the weights, the resolved config and scenario, the model manifest (their
# checksums), meta.json and summary.json; no checkpoint, replay or logs.
#   scripts/export_model.sh RUN_DIR MODEL_DIR
set -euo pipefail
run=${1:?usage: export_model.sh RUN_DIR MODEL_DIR}
out=${2:?usage: export_model.sh RUN_DIR MODEL_DIR}
for f in model.safetensors config.resolved.toml scenario.resolved.toml model.manifest.json meta.json summary.json; do
  [ -f "$run/$f" ] || { echo "error: $run/$f is missing (is the run finished?)" >&2; exit 2; }
done
mkdir -p "$out"
for f in model.safetensors config.resolved.toml scenario.resolved.toml model.manifest.json meta.json summary.json; do
  cp "$run/$f" "$out/$f"
  chmod 644 "$out/$f"
done
echo "exported $run -> $out"
