"""Recordings from ROS bags, as the arrays the rest of the package takes.

:func:`read_bag` reads ROS 1 bags (``.bag``), ROS 2 bags (a folder with its
``metadata.yaml``, or the ``.db3`` or ``.mcap`` file in it) and bare MCAP files
with the `rosbags <https://gitlab.com/ternaris/rosbags>`_ package (pure Python,
no ROS install), an optional dependency: ``pip install ./crates/python[ros]``.
"""

from __future__ import annotations

import numbers
import os
from pathlib import Path
from typing import Dict, List, Optional, Sequence, Tuple, Union

import numpy as np

__all__ = ["read_bag"]

PathLike = Union[str, "os.PathLike[str]"]


def _rosbags():
    try:
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore
    except ImportError as e:  # pragma: no cover - exercised only without the extra
        raise ImportError(
            "supportive.io.read_bag needs the rosbags package: pip install ./crates/python[ros] (or pip install rosbags)"
        ) from e
    return AnyReader, Stores, get_typestore


# Message types that describe a message rather than measure anything.
_METADATA = {"Header", "Time", "Duration", "MultiArrayLayout", "MultiArrayDimension"}


def _numbers(value, where: str) -> List[float]:
    """Every number in a message value, flattened in definition order.

    Numbers, booleans and numeric arrays are features; nested messages and
    lists of them are walked field by field; strings, times and headers are
    left out, and so are the layouts of multi-arrays.
    """
    if isinstance(value, (bool, np.bool_)):
        return [float(value)]
    if isinstance(value, numbers.Number):
        return [float(value)]
    if isinstance(value, np.ndarray):
        if value.dtype.kind not in "biuf":
            raise ValueError(f"{where}: an array of {value.dtype} is not numeric")
        return [float(v) for v in value.ravel()]
    if isinstance(value, (str, bytes)):
        return []
    if isinstance(value, (list, tuple)):
        out: List[float] = []
        for i, v in enumerate(value):
            out.extend(_numbers(v, f"{where}[{i}]"))
        return out
    msgtype = getattr(value, "__msgtype__", None)
    if msgtype is not None:
        if msgtype.rsplit("/", 1)[-1] in _METADATA:
            return []
        out = []
        for name in getattr(value, "__dataclass_fields__", {}):
            if name.startswith("__"):
                continue
            out.extend(_numbers(getattr(value, name), f"{where}.{name}"))
        return out
    raise ValueError(f"{where}: a value of type {type(value).__name__} is not a number")


def _field(msg, path: str, where: str):
    """The value at a dotted field path (``pose.position.x``, ``data[2]``)."""
    value = msg
    for part in path.split("."):
        name, _, rest = part.partition("[")
        if name:
            if not hasattr(value, name):
                fields = [f for f in getattr(value, "__dataclass_fields__", {}) if not f.startswith("__")]
                raise ValueError(f"{where}: no field `{path}` (`{name}` is not one of {fields})")
            value = getattr(value, name)
        while rest:
            index, _, rest = rest.partition("]")
            rest = rest.lstrip("[")
            try:
                value = value[int(index)]
            except (ValueError, IndexError, TypeError):
                raise ValueError(f"{where}: field `{path}`: index {index} is out of range") from None
    return value


def _hold(times: np.ndarray, at: np.ndarray) -> np.ndarray:
    """For each time in `at`, the index of the latest of `times` at or before it (-1: none)."""
    return np.searchsorted(times, at, side="right") - 1


def read_bag(
    path: Union[PathLike, Sequence[PathLike]],
    topics: Union[str, Sequence[str]],
    rate: Optional[float] = None,
    fields: Optional[Union[Sequence[str], Dict[str, Sequence[str]]]] = None,
    labels: Optional[str] = None,
    behaviours: Optional[Sequence[str]] = None,
    starts: Optional[str] = None,
) -> Union[Tuple[np.ndarray, np.ndarray], Tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Frames from ROS bags: ``X, lengths`` (and ``Y`` when ``labels`` names a topic).

    * ``path``: one bag or a list of them; each bag is one sequence (or several,
      with ``starts``). ROS 1 ``.bag`` files, ROS 2 bag folders, their ``.db3``
      or ``.mcap`` files, and bare MCAP files.
    * ``topics``: the topics whose messages make the features of a frame, in
      this order. Every number of a message is a feature, flattened in the
      order of its definition (numbers, booleans as 0 or 1, numeric arrays such
      as ``std_msgs/Float32MultiArray``'s ``data`` or ``sensor_msgs/JointState``'s
      ``position``, ``velocity`` and ``effort``, nested messages); strings,
      headers, times and multi-array layouts are left out.
    * ``fields``: the fields to take instead, as dotted paths
      (``"pose.position.x"``, ``"position[2]"``): a list for every topic, or
      ``{topic: [paths]}``.
    * ``rate``: ``None`` gives one frame per message of the first topic, each
      other topic contributing its latest message at or before it; a rate in
      Hz gives frames at ``t0, t0 + 1/rate, ...`` up to the sequence's last
      message, each topic's latest message at or before the frame (zero-order
      hold). ``t0`` is the first time at which every topic has published
      (frames before it would lack features, and are not made).
    * ``labels``: a topic of ``std_msgs/String`` messages naming the behaviours
      due from that message on (several names separated by commas, none for an
      empty string), for demonstrations: ``Y[t, u]`` is 1 when behaviour
      ``behaviours[u]`` is named by the latest labels message at or before
      frame ``t`` (0 before the first one).
    * ``behaviours``: the columns of ``Y``, in order (default: every name the
      labels topic uses, sorted). A name outside the list is an error.
    * ``starts``: a topic whose every message starts a new sequence at its
      time (a task start marker); frames before the first one are dropped.

    ``X`` is ``n_frames x n_features`` (float64), ``lengths`` the sequence
    lengths (int64), ``Y`` ``n_frames x n_behaviours`` (uint8).

    Raises ``ValueError`` naming the bag and the topic or field for a bag that
    cannot be read, a topic it does not have, a field that is missing or not
    numeric, a topic whose feature count changes between messages, or a
    sequence without frames; ``FileNotFoundError`` for a path that does not
    exist; ``ImportError`` without rosbags.
    """
    AnyReader, Stores, get_typestore = _rosbags()
    paths = [path] if isinstance(path, (str, os.PathLike)) else list(path)
    if not paths:
        raise ValueError("read_bag: no bag given")
    topics = [topics] if isinstance(topics, str) else list(topics)
    if not topics:
        raise ValueError("read_bag: no topic given")
    if len(set(topics)) != len(topics):
        raise ValueError(f"read_bag: a topic is named twice in {topics}")
    if rate is not None and not (isinstance(rate, numbers.Real) and np.isfinite(rate) and rate > 0):
        raise ValueError(f"read_bag: rate = {rate!r} must be a positive number of frames per second")
    if isinstance(fields, dict):
        unknown = [t for t in fields if t not in topics]
        if unknown:
            raise ValueError(f"read_bag: fields are given for {unknown}, which are not among the topics {topics}")
        per_topic = {t: list(fields[t]) if t in fields else None for t in topics}
    elif fields is not None:
        if isinstance(fields, str):
            raise ValueError("read_bag: fields must be a list of field paths, or {topic: [paths]}")
        per_topic = {t: list(fields) for t in topics}
    else:
        per_topic = {t: None for t in topics}
    default_store = get_typestore(Stores.ROS2_HUMBLE)

    xs: List[np.ndarray] = []
    ys: List[List[set]] = []
    lengths: List[int] = []
    widths: Dict[str, int] = {}
    for p in paths:
        p = Path(p)
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such bag")
        try:
            reader = AnyReader([p], default_typestore=default_store)
            reader.open()
        except Exception as e:  # rosbags raises its own error types per format
            raise ValueError(f"{p}: cannot read the bag: {e}") from None
        try:
            present = {c.topic for c in reader.connections}
            wanted = topics + [t for t in (labels, starts) if t is not None]
            missing = [t for t in wanted if t not in present]
            if missing:
                raise ValueError(f"{p}: no topic {', '.join(missing)} (the bag has {sorted(present)})")
            times: Dict[str, List[int]] = {t: [] for t in wanted}
            values: Dict[str, List[object]] = {t: [] for t in wanted}
            conns = [c for c in reader.connections if c.topic in times]
            try:
                for con, stamp, raw in reader.messages(connections=conns):
                    topic = con.topic
                    msg = reader.deserialize(raw, con.msgtype)
                    where = f"{p}: topic {topic}, message {len(times[topic])}"
                    if topic == labels:
                        text = getattr(msg, "data", None)
                        if not isinstance(text, str):
                            raise ValueError(f"{where}: a labels message must be a std_msgs/String, not {con.msgtype}")
                        value: object = {n.strip() for n in text.split(",") if n.strip()}
                    elif topic == starts:
                        value = None
                    else:
                        chosen = per_topic[topic]
                        if chosen is None:
                            feats = _numbers(msg, where)
                        else:
                            feats = []
                            for f in chosen:
                                feats.extend(_numbers(_field(msg, f, where), f"{where}, field `{f}`"))
                        width = widths.setdefault(topic, len(feats))
                        if len(feats) != width or width == 0:
                            raise ValueError(
                                f"{where}: {len(feats)} features, where the topic's first message had {width}"
                                if width
                                else f"{where}: the message has no numeric field"
                            )
                        value = feats
                    times[topic].append(stamp)
                    values[topic].append(value)
            except ValueError:
                raise
            except Exception as e:
                raise ValueError(f"{p}: cannot read the messages: {e}") from None
        finally:
            reader.close()
        for t in topics:
            if not times[t]:
                raise ValueError(f"{p}: topic {t} has no message")
        stamps = {t: np.asarray(times[t], dtype=np.int64) for t in wanted}
        t0 = max(int(stamps[t][0]) for t in topics)
        t_end = max(int(stamps[t][-1]) for t in topics)
        if rate is None:
            first = stamps[topics[0]]
            at = first[first >= t0]
        else:
            step = 1e9 / float(rate)
            count = int(np.floor((t_end - t0) / step + 1e-9)) + 1
            at = t0 + np.round(np.arange(count) * step).astype(np.int64)
        columns = []
        for t in topics:
            idx = _hold(stamps[t], at)
            columns.append(np.asarray(values[t], dtype=np.float64)[idx])
        frames = np.concatenate(columns, axis=1)
        if labels is not None:
            li = _hold(stamps[labels], at)
            lab = [values[labels][i] if i >= 0 else set() for i in li]
        else:
            lab = [set()] * len(at)
        # Sequences: the whole bag, or one per start marker.
        if starts is not None:
            bounds = [int(s) for s in stamps[starts]]
            if not bounds:
                raise ValueError(f"{p}: topic {starts} has no message, so no sequence starts")
            cuts = np.searchsorted(at, bounds, side="left")
            pieces = [(cuts[i], cuts[i + 1] if i + 1 < len(cuts) else len(at)) for i in range(len(cuts))]
        else:
            pieces = [(0, len(at))]
        for k, (a, b) in enumerate(pieces):
            if b <= a:
                which = f"sequence {k} (from start message {k} on {starts})" if starts is not None else "the bag"
                raise ValueError(f"{p}: {which} has no frame")
            xs.append(frames[a:b])
            ys.append(lab[a:b])
            lengths.append(int(b - a))
    X = np.concatenate(xs, axis=0)
    L = np.asarray(lengths, dtype=np.int64)
    if labels is None:
        return X, L
    rows = [r for part in ys for r in part]
    seen = sorted(set().union(*rows)) if rows else []
    names = list(behaviours) if behaviours is not None else seen
    unknown = [n for n in seen if n not in names]
    if unknown:
        raise ValueError(f"read_bag: topic {labels} names behaviours {unknown} that are not in {names}")
    col = {n: i for i, n in enumerate(names)}
    Y = np.zeros((len(rows), len(names)), dtype=np.uint8)
    for i, r in enumerate(rows):
        for n in r:
            Y[i, col[n]] = 1
    return X, L, Y
