"""The one thing the fingerprint store takes: a point record, in store units (dBm, dB, uT, HMC5883L counts).

    >>> rec = from_fingerprint(fp, seq=12, kind="grid", x=2.4, y=1.0, heading_deg=90.0)  # a node's point
    >>> rec = PointRecord(7, "grid", 0.6, 0.6, rssi=(RssiReading(107, 1, -61.0),))       # a dataset's
    >>> store.add_point(survey_id, rec)

A survey collected from a node and a dataset imported from phones arrive the same way: the collector turns
each decoded FINGERPRINT into a record (from_fingerprint), the dataset readers (magfuse.datasets) build
records from their files, and the store persists records (docs/store.md, "What the store takes").

from_fingerprint trusts what wirehost.unpack_fingerprint guarantees (integer fields in range, n equal to the
samples listed, a mean exactly when n > 0, no anchor listed twice), and checks what a CRC cannot: that the
statistics are those of the raw samples the message carries, recomputed with the firmware's own averaging
rule (magfuse.fw.sampling: every anchor's n, mean and spread; the field's valid count and overflow flag,
and where it is not calibrated its mean and spread). One that contradicts them is a Contradiction (a
ValueError with one sentence), which the collector counts and skips as it does a corrupt frame. The store
checks what the message cannot know, that every anchor is one of the survey's. PointRecord checks its own
point fields (seq, kind, finite coordinates, labels) when it is made: a bad one is a bug in the code that
built it, a ValueError.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from dataclasses import dataclass

from magfuse.fw import features, sampling
from magfuse.fw.hmc5883l import OVERFLOW
from magfuse.plan import KINDS

Vec3 = tuple[float, ...]  # (x, y, z)


@dataclass(frozen=True)
class RssiReading:
    """What one anchor gave at a point: n_heard readings averaged to mean_dbm (None when n_heard is 0).

    spread_db is None where unknown (a dataset value) or not heard; samples holds the integer dBm readings
    where there are genuine ones (a node always, a dataset rarely), else nothing.
    """

    anchor_id: int
    n_heard: int
    mean_dbm: float | None
    spread_db: float | None = None
    samples: tuple[int, ...] = ()


@dataclass(frozen=True)
class MagReading:
    """The magnetometer at a point: the mean of n_valid readings, uT (None when no reading was valid).

    A node's HMC5883L adds its gain code, every raw count (overflowed axes read hmc5883l.OVERFLOW) and its
    flags; a phone's magnetometer has none of them (gain_code None, no raw counts, flags False), and its
    spread is None where the dataset does not give one.
    """

    n_valid: int
    mean_ut: Vec3 | None
    spread_ut: Vec3 | None = None
    gain_code: int | None = None
    raw: tuple[tuple[int, int, int], ...] = ()
    overflow: bool = False
    calibrated: bool = False
    world_frame: bool = False


@dataclass(frozen=True)
class PointRecord:
    """One measured point, ready for the store.

    rssi: the anchors reported at this point (heard or not); every other anchor of the survey is stored
    as not heard. mag: None without a magnetometer. t_ms: how long the point was sampled (0: a single
    scan, or unknown). node_seq: the FINGERPRINT's own point_seq (None: seq). location: a label shared by
    repeated scans of one physical location (None: the point is its own); split: the dataset's own split.
    """

    seq: int
    kind: str
    x: float
    y: float
    heading_deg: float | None = None
    rssi: tuple[RssiReading, ...] = ()
    mag: MagReading | None = None
    t_ms: int = 0
    node_seq: int | None = None
    location: str | None = None
    split: str | None = None

    def __post_init__(self):
        seq = self.seq
        if isinstance(seq, bool) or not isinstance(seq, numbers.Integral) or seq < 0:
            raise ValueError(f"point seq must be a whole number >= 0, not {seq!r}")
        if self.kind not in KINDS:
            raise ValueError(f"point {seq}: kind must be grid or test, not {self.kind!r}")
        if self.t_ms < 0:
            raise ValueError(f"point {seq}: t_ms must be >= 0, not {self.t_ms}")
        set_ = object.__setattr__  # a frozen dataclass: normalise once, here
        set_(self, "seq", int(seq))
        set_(self, "x", _finite(self.x, "x", seq))
        set_(self, "y", _finite(self.y, "y", seq))
        if self.heading_deg is not None:
            set_(self, "heading_deg", _finite(self.heading_deg, "heading_deg", seq))
        for what in ("location", "split"):
            v = getattr(self, what)
            if v is not None and (not isinstance(v, str) or not v.strip()):
                raise ValueError(f"point {seq}: {what} must be a non-empty string or None, not {v!r}")


class Contradiction(ValueError):
    """A FINGERPRINT whose statistics are not those of the raw samples it carries."""


def contradiction(fp: Mapping) -> str | None:
    """How a decoded FINGERPRINT contradicts its own raw samples, as one sentence; None when every statistic
    it carries is the firmware's own of its samples (sampling.rssi_stats, sampling.mag_stats). A calibrated
    or world-frame field is checked for its count and overflow flag only: its mean and spread come from the
    node's calibration, which the message does not carry."""
    for a in fp["anchors"]:
        got = (a["n"], a["mean_ddbm"], a["spread_ddb"])
        want = sampling.rssi_stats(a["samples"])
        if got != want:
            return (
                f"anchor {a['id']} reports n, mean and spread {got} (0.1 dB) but its {len(a['samples'])} "
                f"samples give {want}"
            )
    m = fp["mag"]
    if m is None:
        return None
    if m["world_frame"] and not m["calibrated"]:
        return "the field is flagged as in the plan's frame but not as calibrated"
    valid = sum(1 for s in m["raw"] if OVERFLOW not in s)
    overflow = valid < len(m["raw"])
    if (m["n"], bool(m["overflow"])) != (valid, overflow):
        return (
            f"the field reports {m['n']} valid samples (overflow {bool(m['overflow'])}) but its "
            f"{len(m['raw'])} raw samples hold {valid} (overflow {overflow})"
        )
    if not m["calibrated"]:
        _, mean, spread, _ = sampling.mag_stats(m["raw"], m["gain"])
        got = (None if m["mean_nt"] is None else tuple(m["mean_nt"]), tuple(m["spread_nt"]))
        if got != (mean, spread):
            return f"the field reports mean and spread {got} nT but its raw samples give {(mean, spread)}"
    return None


def from_fingerprint(
    fp: Mapping,
    seq: int,
    kind: str,
    x: float,
    y: float,
    heading_deg: float | None = None,
    *,
    location: str | None = None,
    split: str | None = None,
) -> PointRecord:
    """The record of a decoded FINGERPRINT (wirehost.unpack_fingerprint) taken at plan point seq, at x, y.

    Wire units become store units (features.decibels: 0.1 dB -> dB(m); features.microtesla: nT -> uT);
    an anchor reported with n = 0 is not heard, with neither mean nor spread. Contradiction when its
    statistics contradict its raw samples (contradiction()).
    """
    why = contradiction(fp)
    if why is not None:
        raise Contradiction(f"FINGERPRINT of point {fp['point_seq']}: {why}")
    dbm, mag_ut = features.from_fingerprint(fp)
    rssi = tuple(
        RssiReading(a["id"], a["n"], mean, features.decibels(a["spread_ddb"]), tuple(a["samples"]))
        if a["n"]
        else RssiReading(a["id"], 0, None)
        for a, mean in zip(fp["anchors"], dbm, strict=True)
    )
    m = fp["mag"]
    mag = None
    if m is not None:
        mag = MagReading(
            m["n"],
            mag_ut,
            None if mag_ut is None else features.microtesla(m["spread_nt"]),
            m["gain"],
            tuple(tuple(s) for s in m["raw"]),
            bool(m["overflow"]),
            bool(m["calibrated"]),
            bool(m["world_frame"]),
        )
    return PointRecord(
        seq, kind, x, y, heading_deg, rssi, mag, fp["t_ms"], fp["point_seq"], location=location, split=split
    )


def _finite(v, what: str, seq) -> float:
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"point {seq}: {what} must be a number, not {v!r}") from None
    if not math.isfinite(f):
        raise ValueError(f"point {seq}: {what} must be finite, not {v!r}")
    return f
