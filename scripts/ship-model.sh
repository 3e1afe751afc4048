#!/usr/bin/env bash
# Copy a `civs train` run into model/artifacts/ (what the repository ships), then check it with
# `civs verify` (which also writes the quantised ONNX, model_int8.onnx, that it checks).
#
#   scripts/ship-model.sh runs/train-full          # the run's final network
#   scripts/ship-model.sh runs/train-full 004      # its checkpoint 004 (chosen on the validation
#                                                  # runs of learning_curve.csv)
set -euo pipefail
run=${1:?usage: scripts/ship-model.sh TRAIN_DIR [CHECKPOINT]}
checkpoint=${2:-}
cd "$(dirname "$0")/.."
civs=(cargo run --release --quiet -p civs-sim --features train --bin civs --)
for f in learning_curve.csv learning_curve.json train.toml; do
    [ -f "$run/$f" ] || { echo "ship-model: $run/$f is missing: is this a civs train folder?" >&2; exit 1; }
done
if [ -n "$checkpoint" ]; then
    src="$run/checkpoints/$checkpoint"
    for f in model.blob weights.bin calibration.states; do
        [ -f "$src/$f" ] || { echo "ship-model: $src/$f is missing (checkpoints of this trainer keep all three)" >&2; exit 1; }
    done
else
    src="$run"
    for f in model.onnx model.blob weights.bin calibration.states; do
        [ -f "$src/$f" ] || { echo "ship-model: $src/$f is missing: is the training finished? (or name a checkpoint)" >&2; exit 1; }
    done
fi
dest=model/artifacts
rm -rf "$dest/checkpoints"
mkdir -p "$dest/checkpoints"
cp "$run"/{learning_curve.csv,learning_curve.json,train.toml} "$dest/"
if [ -n "$checkpoint" ]; then
    cp "$src"/{weights.bin,calibration.states} "$dest/"
    # A checkpoint's blob is int8 only; the shipped one carries the f32 section too (the same
    # weights quantised on the same states give the same int8 section).
    cargo run --release --quiet -p civs-model -- quantize --weights "$dest/weights.bin" \
        --states "$dest/calibration.states" --out "$dest/model.blob"
    "${civs[@]}" export-onnx --weights "$dest/weights.bin" --out "$dest/model.onnx"
    echo "$checkpoint" > "$dest/SHIPPED_CHECKPOINT"
else
    cp "$src"/{model.onnx,model.blob,weights.bin,calibration.states} "$dest/"
    rm -f "$dest/SHIPPED_CHECKPOINT"
fi
# The checkpoints' int8 blobs and states (Figures 8 and 9 plot metrics against training time).
for d in "$run"/checkpoints/[0-9][0-9][0-9]; do
    k=$(basename "$d")
    mkdir -p "$dest/checkpoints/$k"
    cp "$d/model.blob" "$d/state.json" "$dest/checkpoints/$k/"
done
"${civs[@]}" verify --model "$dest" --json "$dest/verify.json" | tee "$dest/verify.txt"
