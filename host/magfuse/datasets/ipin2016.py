"""The IPIN 2016 Wi-Fi + magnetometer dataset (Barsocchi et al.), both campaigns, read in place.

    data = ipin2016.read(folder, aps=8)        # Imported: one PointRecord per place and campaign
    ipin2016.select_aps(ipin2016.read_wifi(folder / "measure1_smartphone_wifi.csv"), places, k)

docs/datasets.md, "ipin2016", says how places, anchors, RSSI and the magnetometer are mapped.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from magfuse.datasets.reading import DatasetError, Imported, csv_rows, number
from magfuse.records import MagReading, PointRecord, RssiReading

FOLDER = "ipin2016_wlan_mag"  # the dataset's folder under the datasets root
NOT_DETECTED = -100  # the dataset's filler for an AP that was not detected
APS = 127
M2_SEQ = 1000  # seq of a campaign-2 point: 1000 + place id (campaign 1: the place id)


def read(
    folder: str | os.PathLike,
    aps: int = 8,
    ap_ids: list[int] | None = None,
    test_split: tuple[str, ...] = (),
    keep_without_mag: bool = False,
) -> Imported:
    """Both campaigns of the IPIN 2016 dataset, one point per place and campaign (docs/datasets.md).

    place_id == PointsMapping.ID (the dataset's inferred mapping); place 0 (no coordinate), places with
    no time window and places whose Wi-Fi row is all -100 are dropped, and so are places whose windows
    hold no magnetometer reading (10 in campaign 2, a gap in its sensor log) unless keep_without_mag.
    The anchors are the `aps` APs most often detected in campaign 1 (never campaign 2, the test data), or
    ap_ids. The magnetometer is the mean (and sample std) of the phone's readings inside the place's
    [arrival, departure] windows.
    """
    folder = Path(folder)
    names = {
        "map": "PointsMapping.csv",
        1: ("measure1_smartphone_wifi.csv", "measure1_timestamp_id.csv", "measure1_smartphone_sens.csv"),
        2: ("measure2_smartphone_wifi.csv", "measure2_timestamp_id.csv", "measure2_phone_sens.csv"),
    }
    for f in (names["map"], *names[1], *names[2]):
        if not (folder / f).is_file():
            raise DatasetError(f"{folder} is not the ipin2016 dataset: {f} is missing")
    coords = _points(folder / names["map"])
    campaigns = {}
    for c in (1, 2):
        wifi_f, win_f, sens_f = (folder / f for f in names[c])
        wifi = read_wifi(wifi_f)
        windows = _windows(win_f)
        ts, mag = _sensors(sens_f)
        campaigns[c] = (wifi, windows, ts, mag, _kept(wifi, windows, coords))
    if ap_ids:
        bad = [a for a in ap_ids if not 1 <= a <= APS]
        if bad:
            raise DatasetError(
                f"--ap-ids {bad[0]} is not an AP column of the ipin2016 Wi-Fi files (1..{APS})"
            )
        if len(set(ap_ids)) != len(ap_ids):
            raise DatasetError(f"--ap-ids lists an AP twice: {ap_ids}")
        chosen = list(ap_ids)
        how = "given with --ap-ids"
    else:
        if not 1 <= aps <= APS:
            raise DatasetError(f"--aps must be between 1 and {APS}, not {aps}")
        chosen = select_aps(campaigns[1][0], campaigns[1][4], aps)
        how = f"the {aps} most often detected in campaign 1 (ties: lower column first)"
    points, no_mag = [], []
    for c in (1, 2):
        wifi, windows, ts, mag, keep = campaigns[c]
        split = f"m{c}"
        kind = "test" if split in test_split else "grid"
        for place in keep:
            inside = np.zeros(len(ts), dtype=bool)
            for arrival, departure in windows[place]:
                inside |= (ts >= arrival) & (ts <= departure)
            b = mag[inside]
            mean = spread = None
            if not len(b) and not keep_without_mag:
                no_mag.append(f"{split} place {place}")
                continue
            if len(b):
                mean = tuple(float(v) for v in b.mean(axis=0))
                spread = tuple(float(v) for v in (b.std(axis=0, ddof=1) if len(b) > 1 else np.zeros(3)))
            row = wifi[place]
            points.append(
                PointRecord(
                    seq=place if c == 1 else M2_SEQ + place,
                    kind=kind,
                    x=coords[place][0],
                    y=coords[place][1],
                    rssi=tuple(
                        RssiReading(a, 1, float(row[a - 1])) for a in chosen if row[a - 1] != NOT_DETECTED
                    ),
                    mag=None if mean is None else MagReading(len(b), mean, spread),
                    t_ms=int(sum(d - a for a, d in windows[place])),
                    location=f"place{place}",
                    split=split,
                )
            )
    notes = (
        f"IPIN 2016 (UCI 377, Barsocchi et al. 2016), both campaigns; place_id == PointsMapping.ID; "
        f"anchors = AP columns {chosen}, {how}; -100 = not detected; magnetometer: mean of the phone's "
        f"readings in the place's time windows, phone frame, uT"
        + (f"; left out for want of a magnetometer reading: {', '.join(no_mag)}" if no_mag else "")
        + (f"; kind test = split {','.join(test_split)}" if test_split else "")
    )
    return Imported(
        [{"id": a, "x": None, "y": None, "z": None} for a in chosen],
        points,
        {"source": f"dataset {folder.name} (ipin2016)", "site": "ISTI-CNR Pisa", "notes": notes},
    )


def wifi_scans(folder: str | os.PathLike) -> list[tuple[int, int, tuple[float, float], list[int]]]:
    """Every Wi-Fi scan of both campaigns as (campaign, place, (x, y), its 127 RSSI values, -100 = not
    detected), the places kept as read() keeps them (a coordinate, a time window, some AP detected) but
    not needing a magnetometer reading. For magfuse.learn.scan.ScanData.from_ipin2016."""
    folder = Path(folder)
    files = ["PointsMapping.csv"] + [
        f"measure{c}_{k}.csv" for c in (1, 2) for k in ("smartphone_wifi", "timestamp_id")
    ]
    for f in files:
        if not (folder / f).is_file():
            raise DatasetError(f"{folder} is not the ipin2016 dataset: {f} is missing")
    coords = _points(folder / files[0])
    out = []
    for c in (1, 2):
        wifi = read_wifi(folder / f"measure{c}_smartphone_wifi.csv")
        windows = _windows(folder / f"measure{c}_timestamp_id.csv")
        out += [(c, p, coords[p], wifi[p]) for p in _kept(wifi, windows, coords)]
    return out


def _kept(wifi, windows, coords) -> list[int]:
    """The places of a campaign with a coordinate, a time window and some AP detected."""
    return sorted(p for p in wifi if p in coords and p in windows and any(v != NOT_DETECTED for v in wifi[p]))


def select_aps(wifi: dict[int, list[int]], places: list[int], k: int) -> list[int]:
    """The k AP columns (1-based) detected at most of the given places; ties go to the lower column.

    wifi is read_wifi(<folder>/measure1_smartphone_wifi.csv): place id -> its 127 RSSI values.
    """
    counts = [0] * APS
    for p in places:
        for j, v in enumerate(wifi[p]):
            counts[j] += v != NOT_DETECTED
    order = sorted(range(APS), key=lambda j: (-counts[j], j))
    return [j + 1 for j in order[:k]]


def _points(path: Path) -> dict[int, tuple[float, float]]:
    coords = {}
    rows = csv_rows(path, delimiter="\t")
    for line, cells in rows:
        if [c.strip().upper() for c in cells] == ["ID", "X", "Y"]:
            continue  # the header
        if len(cells) != 3:
            raise DatasetError(
                f"{path}, line {line}: expected ID, X, Y separated by tabs, found {len(cells)} cells"
            )
        pid = number(cells[0], f"{path}, line {line}, column 1 'ID'")
        coords[int(pid)] = (
            number(cells[1], f"{path}, line {line}, column 2 'X'"),
            number(cells[2], f"{path}, line {line}, column 3 'Y'"),
        )
    return coords


def read_wifi(path: str | os.PathLike) -> dict[int, list[int]]:
    """A campaign's Wi-Fi file: place id -> the RSSI (dBm, -100 = not detected) of the 127 APs."""
    path = Path(path)
    wifi = {}
    for line, cells in csv_rows(path):
        if len(cells) != APS + 1:
            raise DatasetError(f"{path}, line {line}: expected {APS + 1} cells, found {len(cells)}")
        values = []
        for j, t in enumerate(cells):
            v = number(t, f"{path}, line {line}, column {j + 1}")
            if v != int(v):
                raise DatasetError(
                    f"{path}, line {line}, column {j + 1}: '{t.strip()}' is not a whole number"
                )
            values.append(int(v))
        place = values[0]
        if place in wifi:
            raise DatasetError(f"{path}, line {line}: place {place} appears twice")
        wifi[place] = values[1:]
    return wifi


def _windows(path: Path) -> dict[int, list[tuple[int, int]]]:
    windows: dict[int, list[tuple[int, int]]] = {}
    for line, cells in csv_rows(path):
        if len(cells) != 3:
            raise DatasetError(
                f"{path}, line {line}: expected arrival, departure, place id; found {len(cells)} cells"
            )
        a, d, p = (int(number(t, f"{path}, line {line}, column {j + 1}")) for j, t in enumerate(cells))
        if d < a:
            raise DatasetError(f"{path}, line {line}: the departure {d} is before the arrival {a}")
        windows.setdefault(p, []).append((a, d))
    return windows


def _sensors(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Timestamps (ms) and MagneticFieldX/Y/Z (uT) of a phone sensor log."""
    rows = csv_rows(path)
    try:
        _, header = next(rows)
    except StopIteration:
        raise DatasetError(f"{path} is empty") from None
    names = [h.strip() for h in header]
    want = ("timestamp", "MagneticFieldX", "MagneticFieldY", "MagneticFieldZ")
    missing = [w for w in want if w not in names]
    if missing:
        raise DatasetError(f"{path}, line 1: the header has no '{missing[0]}' column")
    idx = [names.index(w) for w in want]
    ts, mag = [], []
    for line, cells in rows:
        if len(cells) != len(names):
            raise DatasetError(
                f"{path}, line {line}: the row has {len(cells)} cells but the header {len(names)}"
            )
        vals = [number(cells[j], f"{path}, line {line}, column {j + 1} '{names[j]}'") for j in idx]
        ts.append(vals[0])
        mag.append(vals[1:])
    return np.array(ts, dtype=float), np.array(mag, dtype=float).reshape(-1, 3)
