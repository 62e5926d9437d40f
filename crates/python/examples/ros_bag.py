"""Recordings from ROS bags into the task-structured model, end to end.

A robot records its feature detector on one topic (here five binary features
as a `std_msgs/Float32MultiArray` at 10 Hz), a marker on another each time a
chair assembly starts, and, for a few demonstrations, the behaviours a person
named as due (`std_msgs/String`). This script writes such bags from simulated
chair assemblies (with rosbags, as a recorder would), reads them back with
`supportive.io.read_bag`, fits `TaskHMM` on the unlabeled bag, labels it from
the demonstration bag, and predicts on the other order of the blocks.

    pip install ./crates/python[ros]
    python crates/python/examples/ros_bag.py [--out DIR]
"""

import argparse
import pathlib
import tempfile

import numpy as np
from rosbags.rosbag2 import Writer
from rosbags.typesys import Stores, get_typestore

import supportive as sp
from supportive.io import read_bag

TASKS = pathlib.Path(__file__).resolve().parents[3] / "configs" / "tasks"
STORE = get_typestore(Stores.ROS2_HUMBLE)
T = STORE.types
SEC = 1_000_000_000


def record(path, X, lengths, Y=None, behaviours=()):
    """One bag: /features at 10 Hz, /task_start before each sequence, /behaviours if labeled."""
    layout = T["std_msgs/msg/MultiArrayLayout"](dim=[], data_offset=0)
    with Writer(path, version=9) as w:
        feats = w.add_connection("/features", "std_msgs/msg/Float32MultiArray", typestore=STORE)
        start = w.add_connection("/task_start", "std_msgs/msg/Empty", typestore=STORE)
        labels = w.add_connection("/behaviours", "std_msgs/msg/String", typestore=STORE) if Y is not None else None
        stamp, row = 0, 0
        for n in lengths:
            w.write(start, stamp, STORE.serialize_cdr(T["std_msgs/msg/Empty"](), "std_msgs/msg/Empty"))
            for _ in range(n):
                if labels is not None:
                    names = ",".join(b for b, on in zip(behaviours, Y[row]) if on)
                    msg = T["std_msgs/msg/String"](data=names)
                    w.write(labels, stamp, STORE.serialize_cdr(msg, "std_msgs/msg/String"))
                msg = T["std_msgs/msg/Float32MultiArray"](layout=layout, data=X[row].astype(np.float32))
                w.write(feats, stamp + 1, STORE.serialize_cdr(msg, "std_msgs/msg/Float32MultiArray"))
                stamp += SEC // 10
                row += 1
            stamp += 5 * SEC  # a pause between assemblies


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", help="folder for the bags (default: a temporary one)")
    args = ap.parse_args()
    out = pathlib.Path(args.out or tempfile.mkdtemp())
    chair = sp.Task.load(TASKS / "chair.toml")
    other = sp.Task.load(TASKS / "chair_transfer.toml")
    behaviours = chair.behaviours
    sigs = sp.signatures(chair, 5, seed=7)
    X, lengths, Y = sp.simulate(chair, 210, seed=7, signatures=sigs)
    n_demo = 10 * 13
    record(out / "unlabeled", X[n_demo:], lengths[10:])
    record(out / "demos", X[:n_demo], lengths[:10], Y[:n_demo], behaviours)
    Xt, Lt, Yt = sp.simulate(other, 50, seed=8, signatures=sigs)
    record(out / "test", Xt, Lt)

    Xu, Lu = read_bag(out / "unlabeled", "/features", starts="/task_start")
    Xd, Ld, Yd = read_bag(out / "demos", "/features", labels="/behaviours", behaviours=behaviours, starts="/task_start")
    Xs, Ls = read_bag(out / "test", "/features", starts="/task_start")
    print(f"read {len(Lu)} unlabeled, {len(Ld)} labeled and {len(Ls)} test sequences from {out}")
    assert (Xd == X[:n_demo]).all() and (Yd == Y[:n_demo]).all()

    model = sp.TaskHMM.fit(chair, Xu, Lu, random_state=0).label(Xd, Ld, Yd, behaviours).on(other)
    P = model.predict_proba(Xs, Ls)
    keep = ~np.isnan(P[:, 0])
    errors = sp.count_errors(sp.decide(P)[keep], Yt[keep]) / len(Ls)
    print(f"top-then-legs: {errors:.2f} errors per trajectory (no information: 8)")


if __name__ == "__main__":
    main()
