#!/usr/bin/env python3
"""Figure 1 under every 8-label subset of the authors' label rules.

The authors' rules (configs/tasks/chair_authors_parts.toml) carry 18 labels per
trajectory; the paper's figures count 8 at K = 1. This script writes one
experiment config per subset of their 8 behaviours that carries exactly 8
labels per trajectory (26 subsets), with one signature per leaf and one per
kind of part (52 configs, `labels.behaviours` selects the subset), runs each
with `cargo xtask experiment`, and prints them sorted by their distance to the
paper's Figure 1 (RMS over every K and demo count), with the Bayes floor and
the HMM's mean errors at 10 demos for K = 1 ... 128.

Usage, from the repository root (about 8 minutes on 2 cores):

    python3 docs/bench/label_subsets.py [OUT_DIR]

OUT_DIR (default results/label_subsets) receives the configs and results.
"""

import csv
import itertools
import json
import subprocess
import sys
from pathlib import Path

# Labels per trajectory of each behaviour under the authors' rules.
COUNTS = {
    "clean_up": 1,
    "bring_screwdriver": 3,
    "bring_front_brackets": 2,
    "bring_back_brackets": 2,
    "bring_dowel": 4,
    "hold": 4,
    "bring_seat": 1,
    "bring_back": 1,
}
TASKS = {"leaf": "chair_authors", "kind": "chair_authors_kinds"}

CONFIG = """name = "{name}"
results = "{results}"
train_task = "{task}"
test_tasks = ["{task}"]
features = 5
train_size = 500
demos = [3, 5, 10, 20]
states = [1, 2, 4, 8, 16, 32, 64, 128]
runs = 10
test_trajectories = 50
delay = 1
threshold = 0.5
seed = 2018
compare_demos = 10

[em]
max_iterations = 100
tolerance = 1e-4
restarts = 1
init = "segmental"
emission_floor = 1e-3

[labels]
fallback = "marginal"
behaviours = [{behaviours}]

[task_hmm]
enabled = false

[paper]
figure1 = "{task_name}"
"""


def main() -> None:
    root = Path(__file__).resolve().parents[2]
    out = Path(sys.argv[1] if len(sys.argv) > 1 else root / "results" / "label_subsets").resolve()
    out.mkdir(parents=True, exist_ok=True)
    subsets = [
        s
        for r in range(1, len(COUNTS) + 1)
        for s in itertools.combinations(COUNTS, r)
        if sum(COUNTS[b] for b in s) == 8
    ]
    rows = []
    for i, subset in enumerate(subsets):
        for sig, task_name in TASKS.items():
            name = f"s{i:02d}_{sig}"
            cfg = out / f"{name}.toml"
            cfg.write_text(
                CONFIG.format(
                    name=name,
                    results=out / name,
                    task=root / "configs" / "tasks" / f"{task_name}.toml",
                    task_name=task_name,
                    behaviours=", ".join(f'"{b}"' for b in subset),
                )
            )
            subprocess.run(
                ["cargo", "xtask", "experiment", str(cfg)], cwd=root, check=True, stdout=subprocess.DEVNULL
            )
            manifest = json.loads((out / name / "manifest.json").read_text())
            with open(out / name / "summary.csv", newline="") as f:
                summary = list(csv.DictReader(f))
            hmm = sorted(
                (int(r["states"]), float(r["mean_errors"]))
                for r in summary
                if r["predictor"] == "hmm" and r["demos"] == "10"
            )
            floor = next(float(r["mean_errors"]) for r in summary if r["predictor"] == "bayes_floor")
            rms = manifest["distance_to_the_paper"]["figure1"]["rms"]
            rows.append((rms, sig, subset, floor, hmm))
    print("| distance to Figure 1 | signatures | behaviours | floor | K = 1 ... 128, 10 demos |")
    print("|---|---|---|---|---|")
    for rms, sig, subset, floor, hmm in sorted(rows):
        errors = ", ".join(f"{e:.2f}" for _, e in hmm)
        print(f"| {rms:.2f} | per {sig} | {', '.join(subset)} | {floor:.2f} | {errors} |")


if __name__ == "__main__":
    main()
