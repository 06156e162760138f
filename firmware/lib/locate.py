"""The positioning estimate as a pure function: the node's windows in, a position out (no I/O).

    win = locate.Windows([1, 2, 3, 4, 5], 10)        # ring buffers, allocated once
    win.add_beacon(anchor_id, rssi_dbm, arrival_tick)  # False for an anchor the model does not use
    win.add_mag((x, y, z))                            # raw HMC5883L counts
    fix = locate.estimate(win, model, now, horizon_ms, ticks_diff, gain, cal, rot, heading_stale)
    # None, or (x_m, y_m, (cov_xx, cov_xy, cov_yy), flags, anchors_missing)

The windows hold each anchor's last n beacons with their arrival ticks and the last n magnetometer samples;
estimate() averages them by the survey's own rule (sampling.rssi_stats, sampling.mag_stats: the integers a
FINGERPRINT carries), builds the model's input vector (features.vector) and runs the model. A beacon older
than horizon_ms (a moving robot heard it elsewhere) is left out. `record(win, ...)` gives the same samples
as a FINGERPRINT's anchors and mag blocks, so a host can check the node's fix against its own model on
exactly the samples the node used. The host's numpy twin is magfuse.locate; tests/vectors/locate.json holds
both to the same answers under CPython and MicroPython.
"""

from array import array

try:  # the host imports this file as magfuse.fw.locate, the board as the top-level locate
    from . import features, sampling
    from .wirepos import FLAG_ANCHOR_MISSING, FLAG_HEADING_STALE, FLAG_WINDOW_FILLING
except ImportError:
    import features
    import sampling
    from wirepos import FLAG_ANCHOR_MISSING, FLAG_HEADING_STALE, FLAG_WINDOW_FILLING


class Windows:
    """Ring buffers of the last n beacons per anchor (RSSI, arrival tick) and the last n magnetometer
    samples; nothing is allocated after __init__."""

    def __init__(self, anchors, n):
        self.anchors = list(anchors)
        self.n = n
        k = len(self.anchors)
        self.rssi = [array("b", bytes(n)) for _ in range(k)]
        self.t = [array("i", bytes(4 * n)) for _ in range(k)]
        self.count = [0] * k
        self.head = [0] * k  # where the next beacon of anchor i goes
        self.mag = [array("h", bytes(6)) for _ in range(n)]
        self.mag_count = 0
        self.mag_head = 0
        self.slot = {}
        for i in range(k):
            self.slot[self.anchors[i]] = i
        self._vals = array("b", bytes(n))
        self._view = memoryview(self._vals)

    def clear(self):
        for i in range(len(self.anchors)):
            self.count[i] = 0
            self.head[i] = 0
        self.mag_count = 0
        self.mag_head = 0

    def add_beacon(self, anchor_id, rssi, t):
        i = self.slot.get(anchor_id)
        if i is None:
            return False
        h = self.head[i]
        self.rssi[i][h] = rssi
        self.t[i][h] = t
        self.head[i] = (h + 1) % self.n
        if self.count[i] < self.n:
            self.count[i] += 1
        return True

    def add_mag(self, raw):
        m = self.mag[self.mag_head]
        m[0] = raw[0]
        m[1] = raw[1]
        m[2] = raw[2]
        self.mag_head = (self.mag_head + 1) % self.n
        if self.mag_count < self.n:
            self.mag_count += 1

    def recent(self, i, now, horizon_ms, ticks_diff):
        """Anchor i's samples heard at most horizon_ms before now, oldest first (a view valid until the
        next call)."""
        n, c = self.n, self.count[i]
        start = (self.head[i] - c) % n
        r, t, out = self.rssi[i], self.t[i], self._vals
        k = 0
        for j in range(c):
            s = (start + j) % n
            if ticks_diff(now, t[s]) <= horizon_ms:
                out[k] = r[s]
                k += 1
        return self._view[:k]

    def mag_samples(self):
        """The magnetometer samples held (in no particular order: the statistics do not depend on it)."""
        if self.mag_count == self.n:
            return self.mag
        return self.mag[: self.mag_count]


def estimate(win, model, now, horizon_ms, ticks_diff, gain, cal=None, rot=None, heading_stale=False):
    """The fix of the windows: None when the model needs the field and there is none, else
    (x_m, y_m, cov, flags, anchors_missing). See the module docstring."""
    n = win.n
    flags = 0
    rssi = []
    missing = 0
    for i in range(len(win.anchors)):
        w = win.recent(i, now, horizon_ms, ticks_diff)
        if not len(w):
            flags |= FLAG_ANCHOR_MISSING
            missing += 1
            rssi.append(None)
            continue
        if len(w) < n:
            flags |= FLAG_WINDOW_FILLING
        rssi.append(features.decibels(sampling.rssi_stats(w)[1]))
    mag_ut = None
    uses_mag = model.feature_set != "rssi"
    if uses_mag and gain is not None and win.mag_count:
        if heading_stale and model.feature_set.endswith("bxbybz"):
            flags |= FLAG_HEADING_STALE
        mag_ut = features.microtesla(sampling.mag_stats(win.mag_samples(), gain, cal, rot)[1])
        if win.mag_count < n:
            flags |= FLAG_WINDOW_FILLING
    if uses_mag and mag_ut is None:
        return None  # without the field the model's input is undefined: no position rather than a wrong one
    x, y = model.predict(features.vector(model.feature_set, rssi, mag_ut, model.floor_dbm))
    grow = 1.0 + missing  # a rough inflation: each anchor not heard widens the uncertainty
    c = model.cov
    return x, y, (c[0] * grow, c[1] * grow, c[2] * grow), flags, missing


def record(win, now, horizon_ms, ticks_diff, point_seq, gain, cal=None, rot=None):
    """The windows' samples as a FINGERPRINT message (the samples estimate() averages); allocates."""
    anchors = []
    for i in range(len(win.anchors)):
        anchors.append(sampling.anchor_record(win.anchors[i], win.recent(i, now, horizon_ms, ticks_diff)))
    mag = None
    if gain is not None:
        mag = sampling.mag_record([tuple(m) for m in win.mag_samples()], gain, cal, rot)
    return {"point_seq": point_seq, "t_ms": 0, "anchors": anchors, "mag": mag}
