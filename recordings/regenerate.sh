#!/usr/bin/env bash
# Regenerates the golden recordings in this directory. Run it on purpose, after a
# change that alters results, and review the diff of `replay --aggregate-only`.
# CI replays every recording here with `pushgrasp replay --verify`.
#
#   recordings/regenerate.sh                       # every recording
#   recordings/regenerate.sh golden-adaptive-prune # only the ones named
#
# golden-protocol1-adaptive-prune is not made here: it was recorded by build 7439e37
# (RunInfo without `protocol`, so protocol 1) and stays as it is, the proof that
# recordings of older builds still verify. Never regenerate it. Nor
# golden-protocol2-l_bracket: golden-l_bracket as build b2683f4 recorded it (protocol 2:
# every stage logs the object model and the plan result it received in full), kept as
# the proof that protocol-2 recordings verify after protocol 3 (received models and
# results logged by reference). Nor golden-protocol3-l_bracket: golden-l_bracket as build
# 7776644 recorded it (protocol 3: the aggregator logs every evaluation result it receives
# in full), the proof that protocol-3 recordings verify after protocol 4 (received
# evaluation results logged by reference).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
bin=target/release/pushgrasp
wanted=("$@")
want() {
  [[ ${#wanted[@]} -eq 0 ]] && return 0
  local w
  for w in "${wanted[@]}"; do [[ "$w" == "$1" ]] && return 0; done
  return 1
}
record() {
  local id=$1
  shift
  want "$id" || return 0
  rm -rf "recordings/$id"
  "$bin" plan "$@" --threads 2 --quiet --record recordings --run-id "$id" > /dev/null
  du -sh "recordings/$id"
}
for shape in l_bracket plug rectangle; do
  record "golden-$shape" --shape "$shape" -n 20 --seed 7
done
# An adaptive run: pruning decides each round's grasps (Allocation events),
# the leases carry the subsets, the workers evaluate only those.
record golden-adaptive-prune --shape t_bracket -n 60 --seed 7 --policy prune:round=5
