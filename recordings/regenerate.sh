#!/usr/bin/env bash
# Regenerates the golden recordings in this directory. Run it on purpose, after a
# change that alters results, and review the diff of `replay --aggregate-only`.
# CI replays every recording here with `pushgrasp replay --verify`.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/pushgrasp
for shape in l_bracket plug rectangle; do
  rm -rf "recordings/golden-$shape"
  "$bin" plan --shape "$shape" -n 20 --seed 7 --threads 2 --quiet \
    --record recordings --run-id "golden-$shape" > /dev/null
done
du -sh recordings/golden-*
