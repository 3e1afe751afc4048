#!/usr/bin/env bash
# Copy a finished `civs train` run into model/artifacts/ (what the repository ships), then check
# it with `civs verify`. Usage: scripts/ship-model.sh runs/train-full
set -euo pipefail
run=${1:?usage: scripts/ship-model.sh TRAIN_DIR}
cd "$(dirname "$0")/.."
for f in model.onnx model.blob weights.bin calibration.states learning_curve.csv learning_curve.json train.toml; do
    [ -f "$run/$f" ] || { echo "ship-model: $run/$f is missing: is the training finished?" >&2; exit 1; }
done
dest=model/artifacts
mkdir -p "$dest/checkpoints"
cp "$run"/{model.onnx,model.blob,weights.bin,calibration.states,learning_curve.csv,learning_curve.json,train.toml} "$dest/"
# The checkpoints' int8 blobs and states (Figures 8 and 9 plot metrics against training time).
for d in "$run"/checkpoints/[0-9][0-9][0-9]; do
    k=$(basename "$d")
    mkdir -p "$dest/checkpoints/$k"
    cp "$d/model.blob" "$d/state.json" "$dest/checkpoints/$k/"
done
cargo run --release --quiet -p civs-sim --features train --bin civs -- verify --model "$dest" --json "$dest/verify.json" | tee "$dest/verify.txt"
