#!/usr/bin/env bash
# Trains every variant in turn (each resumes from its checkpoint), ships Full, then evaluates all of them.
# Progress: data/training/train_all.log.
set -euo pipefail
cd "$(dirname "$0")/.."
mkdir -p data/training
for variant in full no_offset vision_only full_aug; do
    ship=""; [[ $variant == full ]] && ship="--ship"
    .venv/bin/python tools/train.py --variant "$variant" $ship
done
