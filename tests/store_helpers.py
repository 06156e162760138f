"""Deterministic FINGERPRINT dicts and their point records for store tests (also imported by the child
process of the kill test).

>>> fp = make_fingerprint(7, (1, 2, 3), unheard=(2,))
>>> fp["anchors"][1]["n"], fp["anchors"][1]["mean_ddbm"]
(0, None)
"""

from __future__ import annotations

import random

from magfuse.fw import sampling
from magfuse.fw.hmc5883l import OVERFLOW
from magfuse.records import PointRecord, from_fingerprint


def make_fingerprint(
    seq: int,
    anchor_ids=(1, 2, 3, 4),
    unheard=(),
    omitted=(),
    with_mag: bool = True,
    n: int = 10,
    overflow_samples: int = 0,
) -> dict:
    """A self-consistent fingerprint whose values depend only on seq (the same seq, the same values): its
    statistics are the firmware's own of its samples (sampling.anchor_record, mag_record).

    unheard: anchors reported with n = 0; omitted: anchors left out of the message altogether;
    overflow_samples: how many of the n magnetometer samples read -4096 on one axis.
    """
    rnd = random.Random(seq * 7919 + 17)
    anchors = []
    for aid in anchor_ids:
        if aid in omitted:
            continue
        if aid in unheard:
            anchors.append({"id": aid, "n": 0, "samples": [], "mean_ddbm": None, "spread_ddb": 0})
            continue
        k = rnd.randint(1, n)
        anchors.append(sampling.anchor_record(aid, [rnd.randint(-95, -40) for _ in range(k)]))
    mag = None
    if with_mag:
        raw = [
            (rnd.randint(-2048, 2047), rnd.randint(-2048, 2047), rnd.randint(-2048, 2047)) for _ in range(n)
        ]
        for i in range(overflow_samples):
            raw[i] = (raw[i][0], OVERFLOW, raw[i][2])
        valid = n - overflow_samples
        mag = sampling.mag_record(raw, 1)  # the firmware's own statistics of its raw samples
        if seq % 2:  # "calibrated" on odd seqs: a mean and spread the raw counts alone do not give
            mag.update(
                calibrated=True,
                mean_nt=None if valid == 0 else tuple(rnd.randint(-60000, 60000) for _ in range(3)),
                spread_nt=(rnd.randint(0, 900), rnd.randint(0, 900), rnd.randint(0, 900)),
            )
    return {"point_seq": seq, "t_ms": 1000 + seq, "anchors": anchors, "mag": mag}


def make_record(seq: int, anchor_ids=(1, 2, 3, 4), fp: dict | None = None, **kw) -> PointRecord:
    """The record of fingerprint fp (default make_fingerprint(seq, anchor_ids, **kw)) at plan_xy(seq); kind
    test from seq 1000 on. location and split in kw go to the record."""
    labels = {k: kw.pop(k) for k in ("location", "split") if k in kw}
    x, y, h = plan_xy(seq)
    fp = fp if fp is not None else make_fingerprint(seq, anchor_ids, **kw)
    return from_fingerprint(fp, seq, "test" if seq >= 1000 else "grid", x, y, h, **labels)


def plan_xy(seq: int) -> tuple[float, float, float | None]:
    """A made-up plan position and heading for seq (heading only on odd seqs)."""
    return (0.2 * (seq % 40), 0.2 * (seq // 40), 90.0 if seq % 2 else None)
