"""Feature vectors of the paper's seven input combinations, defined once for the board and the host.

    >>> vector("rssi+bxy_bz", [-61.0, None, -75.5], (12.0, -16.0, -43.0))
    [-61.0, -100.0, -75.5, 20.0, -43.0]
    >>> scale([-40.0, 0.0], [-90.0, 0.0], [-40.0, 40.0])
    [1.0, -1.0]

Order: the RSSI of each anchor in the model's anchor order, then the magnetic part (Sarcevic et al. 2023,
Sec. 4.1): "bxbybz" = Bx, By, Bz; "bxy_bz" = Bxy (eq. 3), Bz; "bxyz" = |B| (eq. 2); all in uT.
An anchor not heard takes FLOOR_DBM (-100 dBm, below the ESP32's -97 dBm sensitivity, so "not heard"
reads as "weaker than anything heard"); no made-up value ever stands for a heard one. Scaling is min-max
to [-1, 1] with the constants fitted on training data (mapminmax); a constant input maps to 0.
The host computes the same in numpy (magfuse.features) and a test holds the two equal.

A FINGERPRINT carries integers: RSSI in 0.1 dB (mean_ddbm, spread_ddb), the field in nT (mean_nt,
spread_nt). decibels() and microtesla() turn them into the dBm/dB and uT the features and the store use,
and from_fingerprint() gives a message's inputs for vector():

    >>> from_fingerprint({"anchors": [{"id": 1, "mean_ddbm": -607}, {"id": 2, "mean_ddbm": None}],
    ...                   "mag": {"mean_nt": (21034, -3301, -43020)}})
    ([-60.7, None], (21.034, -3.301, -43.02))
"""

FLOOR_DBM = -100.0
SETS = ("rssi", "bxbybz", "bxy_bz", "bxyz", "rssi+bxbybz", "rssi+bxy_bz", "rssi+bxyz")
MAG_WIDTH = {"": 0, "bxbybz": 3, "bxy_bz": 2, "bxyz": 1}


def decibels(tenths):
    """A FINGERPRINT's 0.1 dB integer (mean_ddbm, spread_ddb) in dB or dBm; None (not heard) stays None."""
    return None if tenths is None else tenths / 10.0


def microtesla(nt):
    """An (x, y, z) field or spread in nT as a tuple in uT; None (no valid sample) stays None."""
    if nt is None:
        return None
    return (nt[0] / 1000.0, nt[1] / 1000.0, nt[2] / 1000.0)


def from_fingerprint(fp, anchors=None):
    """(rssi_dbm, mag_ut) of a decoded FINGERPRINT, the inputs of vector(): the mean RSSI of each anchor in
    the message's order, or in the order of the ids `anchors` (None where not heard or not reported), and
    the mean field in uT, None without a magnetometer or a valid sample."""
    if anchors is None:
        rssi = [decibels(a["mean_ddbm"]) for a in fp["anchors"]]
    else:
        by_id = {}
        for a in fp["anchors"]:
            by_id[a["id"]] = a["mean_ddbm"]
        rssi = [decibels(by_id.get(i)) for i in anchors]
    m = fp["mag"]
    return rssi, None if m is None else microtesla(m["mean_nt"])


def parse(name):
    """(uses_rssi, magnetic part) of a feature set name; ValueError naming the known sets."""
    if name not in SETS:
        raise ValueError("unknown feature set '" + str(name) + "' (known: " + ", ".join(SETS) + ")")
    if name == "rssi":
        return True, ""
    if name.startswith("rssi+"):
        return True, name[5:]
    return False, name


def width(name, n_anchors):
    """Number of inputs of a feature set for n_anchors anchors."""
    rssi, mag = parse(name)
    return (n_anchors if rssi else 0) + MAG_WIDTH[mag]


def vector(name, rssi_dbm, mag_ut, floor_dbm=FLOOR_DBM):
    """The raw (unscaled) inputs: rssi_dbm per anchor in model order (None = not heard), mag_ut (x, y, z)."""
    rssi, mag = parse(name)
    out = []
    if rssi:
        for v in rssi_dbm:
            out.append(floor_dbm if v is None else float(v))
    if mag:
        if mag_ut is None:
            raise ValueError("feature set '" + name + "' needs a magnetometer reading")
        bx, by, bz = float(mag_ut[0]), float(mag_ut[1]), float(mag_ut[2])
        if mag == "bxbybz":
            out.extend((bx, by, bz))
        elif mag == "bxy_bz":
            out.extend(((bx * bx + by * by) ** 0.5, bz))
        else:
            out.append((bx * bx + by * by + bz * bz) ** 0.5)
    return out


def scale(vec, lo, hi):
    """Min-max to [-1, 1] with training constants lo, hi; an input that was constant in training maps to 0."""
    out = []
    for i in range(len(vec)):
        span = hi[i] - lo[i]
        out.append(0.0 if span <= 0 else 2.0 * (vec[i] - lo[i]) / span - 1.0)
    return out
