#!/usr/bin/env bash
# EM cost per frame against the frames per sequence, both engines, one
# thread, for docs/PERFORMANCE.md ("Long sequences"; its sparse table was
# measured on two threads: add `16 2` to the framerate lines):
#   - the task-structured model on the chair (sparse engine, 1,123 states:
#     16 duration states per leaf), 20 trajectories with durations uniform
#     on MIN..MAX frames per leaf (crates/task-hmm/examples/framerate.rs);
#   - task_hmm::fit with its defaults on 50 trajectories at 30 to 300
#     frames per leaf (phase-type durations; crates/task-hmm/examples/sensor_fit.rs);
#   - BernoulliHMM(32) (dense engine) on 2,800,000 frames in sequences of
#     mixed lengths within a quarter of L, the lengths in turn in one process
#     so that the ratios are measured side by side
#     (crates/hmm-core/examples/lengths.rs).
#
#   bash docs/bench/framerate.sh
set -euo pipefail
cd "$(dirname "$0")/../.."
bin="${CARGO_TARGET_DIR:-target}/release/examples"
cargo build --release -q -p task-hmm --example framerate --example sensor_fit
cargo build --release -q -p hmm-core --example lengths
echo "## sparse: task_hmm on the chair, 20 trajectories, 3 EM iterations"
for range in "1 5" "5 15" "10 30" "20 60" "50 150" "30 300" "150 1500"; do
    # shellcheck disable=SC2086
    "$bin"/framerate $range 20 3
done
echo "## sparse: the same with 4 phases per leaf (283 states)"
for range in "4 12" "150 1500"; do
    # shellcheck disable=SC2086
    "$bin"/framerate $range 20 3 phases:4
done
echo "## sparse: task_hmm::fit with its defaults (phase-type durations), 50 trajectories"
"$bin"/sensor_fit 30 300 50 4
echo "## dense: BernoulliHMM(32), 2,800,000 frames per length, 5 rounds of 3 EM iterations at each length in turn"
"$bin"/lengths 32 13,120,1247,10000 2800000 3 5
