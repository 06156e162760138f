"""The position head's constant-velocity Kalman filter: see track.py, whose for_model() makes it.

k = trackkf.KalmanFilter(track.params_of(model))
x, y, cov, flags = k.step((x_m, y_m), (cxx, cxy, cyy), dt_s, odo)
"""

try:  # the host imports this file as magfuse.fw.trackkf, the board as the top-level trackkf
    from .track import DEFAULTS
    from .wirepos import FLAG_FILTERED, FLAG_OUTLIER, FLAG_REINIT
except ImportError:
    from track import DEFAULTS
    from wirepos import FLAG_FILTERED, FLAG_OUTLIER, FLAG_REINIT


def motion_var(p, dt, odo):
    """The motion's variance per axis (m^2) over dt seconds, and its squared displacement (the grid filter
    computes the same in integers: trackgrid.GridFilter.run)."""
    if odo is None:
        s = p[1] * dt / 2
        return s * s + p[2] * dt
    d2 = odo[0] * odo[0] + odo[1] * odo[1]
    return p[4] * p[4] * d2 + p[2] * dt


class KalmanFilter:
    def __init__(self, params=DEFAULTS):
        self.p = params
        self.s = [0.0] * 4  # x, y, vx, vy
        self.cov = [0.0] * 16  # 4 x 4, row major
        self._k = [0.0] * 8  # the gain, 4 x 2
        self._h = [0.0] * 8  # the covariance's first two rows before an update
        self.reset()

    def reset(self):
        self.started = False
        self.outliers = 0

    def _start(self, z, r):
        s, c = self.s, self.cov
        v = self.p[1] / 2
        for i in range(16):
            c[i] = 0.0
        s[0], s[1], s[2], s[3] = z[0], z[1], 0.0, 0.0
        c[0], c[1], c[4], c[5] = r[0], r[1], r[1], r[2]
        c[10] = c[15] = v * v
        self.started = True
        self.outliers = 0

    def _out(self, flags):
        c = self.cov
        return self.s[0], self.s[1], (c[0], c[1], c[5]), flags

    def _predict(self, dt, odo):
        s, c, p = self.s, self.cov, self.p
        if odo is None:
            s[0] += s[2] * dt
            s[1] += s[3] * dt
            # P = F P F^T with F = [[I, dt I], [0, I]]: rows then columns
            for i in range(4):
                c[i] += dt * c[8 + i]
                c[4 + i] += dt * c[12 + i]
            for i in range(4):
                c[4 * i] += dt * c[4 * i + 2]
                c[4 * i + 1] += dt * c[4 * i + 3]
            q = p[2]
            a, b = q * dt * dt * dt / 3, q * dt * dt / 2
            c[0] += a
            c[5] += a
            c[2] += b
            c[8] += b
            c[7] += b
            c[13] += b
            c[10] += q * dt
            c[15] += q * dt
            return
        var = motion_var(p, dt, odo)
        s[0] += odo[0]
        s[1] += odo[1]
        for i in (2, 3, 6, 7, 8, 9, 11, 12, 13, 14):
            c[i] = 0.0
        c[0] += var
        c[5] += var
        if dt > 0:
            s[2] = odo[0] / dt
            s[3] = odo[1] / dt
            c[10] = c[15] = var / (dt * dt)

    def step(self, z, r, dt_s, odo=None):
        """One fix z = (x, y) m with covariance r = (xx, xy, yy) m^2: see the module docstring."""
        flags = FLAG_FILTERED
        if not self.started:
            self._start(z, r)
            return self._out(flags | FLAG_REINIT)
        self._predict(dt_s, odo)
        s, c = self.s, self.cov
        sxx, sxy, syy = c[0] + r[0], c[1] + r[1], c[5] + r[2]
        det = sxx * syy - sxy * sxy
        ex, ey = z[0] - s[0], z[1] - s[1]
        if det <= 0:
            d2 = 0.0
        else:
            ixx, ixy, iyy = syy / det, -sxy / det, sxx / det
            d2 = ex * (ixx * ex + ixy * ey) + ey * (ixy * ex + iyy * ey)
        if det <= 0 or d2 > self.p[3]:
            self.outliers += 1
            if self.outliers >= self.p[5]:
                self._start(z, r)
                return self._out(flags | FLAG_REINIT)
            return self._out(flags | FLAG_OUTLIER)
        self.outliers = 0
        # K = P H^T S^-1 (4 x 2); x += K e; P -= K (H P), H P being P's first two rows (kept in h first)
        k, h = self._k, self._h
        for j in range(8):
            h[j] = c[j]
        for i in range(4):
            pa, pb = c[4 * i], c[4 * i + 1]
            k[2 * i] = pa * ixx + pb * ixy
            k[2 * i + 1] = pa * ixy + pb * iyy
        for i in range(4):
            s[i] += k[2 * i] * ex + k[2 * i + 1] * ey
            for j in range(4):
                c[4 * i + j] -= k[2 * i] * h[j] + k[2 * i + 1] * h[4 + j]
        v2 = s[2] * s[2] + s[3] * s[3]
        vm = self.p[1]
        if v2 > vm * vm:
            f = vm / v2**0.5
            s[2] *= f
            s[3] *= f
        return self._out(flags)
