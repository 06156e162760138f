"""Feature matrices of AP scans (seed 001, Abaci et al. 2024, Table 1): RCI, SFE, RCI+SFE and dBm.

    enc = ScanEncoder.fit(data.rows(train), "rci+sfe")   # the APs heard in training, their channels
    X = enc.transform(data)                               # (N, F) raw inputs; enc.names: the columns
    scaler = MinMax.fit(X[train])                         # as every feature matrix (magfuse.features)

The sets (docs/scan.md):
  rci      per AP of the encoder: dBm_<ap> (its RSS, NOT_HEARD when not heard) and, where the data gives
           channels, CH_<ap> (the AP's channel when heard, 0 when not: the paper's CH_X)
  sfe      per scan, over the encoder's APs heard in it: dB_min, dB_max, dB_mean, dB_std (population), the
           column (0-based) of the weakest and of the strongest AP (ties: the first column), the number of APs
           heard, then, where the data gives channels, the channel of the weakest and of the strongest AP,
           the number of distinct channels, the most and the least frequent channel (ties: the lower one)
  rci+sfe  the two side by side
  dbm      the dBm_<ap> columns of RCI alone (the paper's "dBm" set of its AP selection, Table 7)

The not-heard rule: an AP not heard in a scan has NOT_HEARD dBm in RCI (the anchors' floor, -100 dBm, below
every RSS a scan reports) and takes no part in SFE's statistics; a scan that heard none of the encoder's APs
has dB_min = dB_max = dB_mean = NOT_HEARD, dB_std 0, the columns -1, the channels 0 and no AP counted. The
train/test rule: the encoder's APs are those heard in at least one training scan (or a given selection), in
the data's column order; an AP heard only in test scans is ignored (no column, no part in SFE), and an
encoder AP absent from a scan, or from a dataset's columns altogether, is not heard there. Where the data
has no channels (every channel UNKNOWN_CHANNEL, ipin2016) the channel columns are left out, not filled
with a constant.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magfuse.errors import UserError
from magfuse.features import FLOOR_DBM
from magfuse.learn.budget import DEFAULT_BOARD
from magfuse.learn.dataset import Dataset
from magfuse.learn.registry import Context, Sweep
from magfuse.learn.scan import UNKNOWN_CHANNEL, ScanData

SCAN_SETS = ("rci", "sfe", "rci+sfe", "dbm")
NOT_HEARD = FLOOR_DBM  # dBm of an AP not heard, as for an anchor (magfuse.features)
LABELS = {"rci": "RCI", "sfe": "SFE", "rci+sfe": "RCI+SFE", "dbm": "dBm"}
BOARD_SETS = {
    "dbm": "scan:dbm",
    "rci": "scan:rci",
}  # the sets the board computes -> the artifact's feature set


def parse_scan_set(name: str) -> tuple[bool, bool]:
    """(uses RCI's dBm, uses SFE) of a scan feature set; one sentence for an unknown one."""
    if name not in SCAN_SETS:
        raise UserError(f"unknown scan feature set {name!r} (known: {', '.join(SCAN_SETS)})")
    return name != "sfe", name in ("sfe", "rci+sfe")


@dataclass
class ScanEncoder:
    """A scan feature set over a fixed list of APs (fitted on training scans): transform gives its matrix."""

    fset: str
    bssids: np.ndarray  # (K,) the APs the features are over, in order
    channel: np.ndarray  # (K,) their channels
    not_heard: float = NOT_HEARD

    @classmethod
    def fit(cls, train: ScanData, fset: str, bssids=None, not_heard: float = NOT_HEARD) -> ScanEncoder:
        """The encoder of fset over the APs heard in at least one of the training scans (the data's order),
        or over the given bssids (a selection made on the same training scans)."""
        parse_scan_set(fset)
        if bssids is None:
            heard = np.isfinite(train.rssi).any(axis=0)
            bssids = train.bssids[heard]
        if not len(bssids):
            raise UserError(f"the training scans of {train.name} heard no AP: there is nothing to learn from")
        cols = {b: j for j, b in enumerate(train.bssids.tolist())}
        missing = [b for b in bssids if b not in cols]
        if missing:
            raise UserError(f"the training scans of {train.name} have no AP {missing[0]}")
        idx = [cols[b] for b in bssids]
        return cls(fset, np.asarray(train.bssids[idx]), np.asarray(train.channel[idx]), float(not_heard))

    @property
    def has_channels(self) -> bool:
        return bool((self.channel != UNKNOWN_CHANNEL).any())

    @property
    def names(self) -> list[str]:
        """The name of each column of transform's matrix."""
        rci, sfe = parse_scan_set(self.fset)
        out: list[str] = []
        if rci:
            out += [f"dBm_{b}" for b in self.bssids]
            if self.has_channels and self.fset != "dbm":
                out += [f"CH_{b}" for b in self.bssids]
        if sfe:
            out += ["dB_min", "dB_max", "dB_mean", "dB_std", "AP_min", "AP_max", "n_aps"]
            if self.has_channels:
                out += ["CH_min", "CH_max", "n_channels", "CH_most", "CH_least"]
        return out

    def rssi_of(self, data: ScanData) -> np.ndarray:
        """(N, K) dBm of the encoder's APs in data's scans, NaN where not heard (or not among its columns)."""
        cols = {b: j for j, b in enumerate(data.bssids.tolist())}
        out = np.full((len(data), len(self.bssids)), np.nan)
        for k, b in enumerate(self.bssids.tolist()):
            j = cols.get(b)
            if j is not None:
                out[:, k] = data.rssi[:, j]
        return out

    def transform(self, data: ScanData) -> np.ndarray:
        """The raw feature matrix (N, len(names)) of data's scans."""
        rci, sfe = parse_scan_set(self.fset)
        r = self.rssi_of(data)
        heard = np.isfinite(r)
        parts = []
        if rci:
            parts.append(np.where(heard, r, self.not_heard))
            if self.has_channels and self.fset != "dbm":
                parts.append(np.where(heard, self.channel[None, :], 0))
        if sfe:
            parts.append(self._sfe(r, heard))
        return np.column_stack(parts).astype(float)

    def _sfe(self, r: np.ndarray, heard: np.ndarray) -> np.ndarray:
        n = len(r)
        any_heard = heard.any(axis=1)
        lo = np.where(heard, r, np.inf)
        hi = np.where(heard, r, -np.inf)
        weakest, strongest = lo.argmin(axis=1), hi.argmax(axis=1)  # ties: the first column
        count = heard.sum(axis=1)
        safe = np.maximum(count, 1)
        mean = np.where(heard, r, 0.0).sum(axis=1) / safe
        var = np.where(heard, (r - mean[:, None]) ** 2, 0.0).sum(axis=1) / safe
        rows = np.arange(n)
        cols = [
            np.where(any_heard, lo[rows, weakest], self.not_heard),
            np.where(any_heard, hi[rows, strongest], self.not_heard),
            np.where(any_heard, mean, self.not_heard),
            np.sqrt(var),
            np.where(any_heard, weakest, -1),
            np.where(any_heard, strongest, -1),
            count,
        ]
        if self.has_channels:
            ch = self.channel
            cols += [
                np.where(any_heard, ch[weakest], 0),
                np.where(any_heard, ch[strongest], 0),
            ]
            chans = np.unique(ch)
            # per scan and channel: how many of its heard APs are on it
            per = np.stack([(heard & (ch == c)[None, :]).sum(axis=1) for c in chans], axis=1)
            present = per > 0
            most = chans[np.where(present, per, -1).argmax(axis=1)]
            least = chans[np.where(present, per, np.iinfo(np.int64).max).argmin(axis=1)]
            cols += [
                present.sum(axis=1),
                np.where(any_heard, most, 0),
                np.where(any_heard, least, 0),
            ]
        return np.column_stack(cols).astype(float)


def context_of(
    train: ScanData, enc: ScanEncoder, seed: int = 0, sweep: Sweep | None = None, board: str = DEFAULT_BOARD
) -> Context:
    """The registry Context of a model fitted on these training scans with enc's features: the chosen APs'
    dBm as the survey's RSSI (NaN = not heard) where the set has RCI, none for SFE alone; the locations as
    the groups its own held-out part keeps whole; the board's budget less what a scan model of them holds
    beyond an anchor model (budget.scan_reserve), so mlp-auto and mlp-cells choose only what export takes."""
    rci, _ = parse_scan_set(enc.fset)
    rssi = enc.rssi_of(train) if rci else np.empty((len(train), 0))
    d = Dataset(
        train.name,
        train.xy,
        train.kind,
        train.location,
        rssi,
        None,
        tuple(enc.bssids.tolist()) if rci else (),
        None,
        train.split,
        enc.not_heard,
    )
    from magfuse.learn.budget import scan_reserve

    # what the board holds beside a model of these inputs: a set the board runs (dBm, RCI) carries an AP
    # table and its positioning code instead of an anchor list; a set it does not run reserves nothing
    reserve = scan_reserve(len(enc.bssids), BOARD_SETS[enc.fset]) if enc.fset in BOARD_SETS else 0
    return Context(
        d,
        "rssi",
        seed,
        sweep or Sweep(),
        board,
        groups=train.location,
        reserve_bytes=reserve,
        reserve_for="a scan model",
    )
