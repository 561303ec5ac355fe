#!/usr/bin/env bash
# Trains every variant in turn (each resumes from its checkpoint) and ships Full. Extra arguments go to each
# tools/train.py run, e.g. `bash tools/train_all.sh --set optim.max_epochs=15`. Progress: data/training/train_all.log.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p data/training
for variant in ${ECS_VARIANTS:-full no_offset vision_only full_aug}; do
    ship=""; [[ $variant == full ]] && ship="--ship"
    .venv/bin/python tools/train.py --variant "$variant" $ship "$@"
done
