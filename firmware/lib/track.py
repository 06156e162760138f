"""The node's tracking filters: consecutive fixes of a moving robot tied together (no I/O, no allocation
that grows with the model: every array is allocated once, in the constructor).

    f = track.for_model(model)               # None when the artifact's tracking section is off
    f.step(meas, dt_s, odo)                  # -> (x_m, y_m, (cov_xx, cov_xy, cov_yy), flags)
    f.reset()                                # forget the track: the next step starts from its fix

    g = track.GridFilter(spec, params)       # the cells head: a grid (HMM forward) filter over the cells
    g.step(logits, dt_s, odo=None)           # logits: the model's C integer cell logits (1/1024 of a base-2
                                             # exponent: mlpq.Model.cell_logits() after an inference)
    k = track.KalmanFilter(params)           # the position head: a constant-velocity Kalman filter
    k.step((x, y), (cxx, cxy, cyy), dt_s, odo=None)

params = (temperature, v_max_mps, q, gate, odo_sigma_frac, reinit_after), defaults DEFAULTS; spec =
(cell_m, nx, ny, lattice, centres_cm) as grid_spec() builds it from an artifact. odo = (dx_m, dy_m), the
robot's displacement since the previous fix in the plan (world) frame, or None. The host's numpy twin is
magfuse.track (the same numbers: tests/vectors/track.json under CPython and both MicroPython ports).

**Grid filter** (docs/model-format.md, "Tracking"). The cells of an mlp-cells model are squares of cell_m
on the floor's grid; the posterior lives on their bounding lattice (nx x ny, cell o at lattice[o]) as
integers, the largest 2^14. Predict: a separable convolution by a motion kernel per axis, the shift
(odometry, in cells) as linear interpolation between two lattice offsets and the spread as a discrete
kernel of variance var (in cells^2): three taps (a, 1 - 2a, a), a = var / 2, up to var = 1/2, a sampled
Gaussian above (at most KMAX cells each side). var = ((odo_sigma_frac |odo|)^2 + q dt) / cell_m^2 with
odometry, ((v_max dt / 2)^2 + q dt) / cell_m^2 without (a random walk whose 2-sigma step is v_max dt).
Update: the prior times the cells' likelihood 2^(-temperature d / 1024), d the logit's distance from the
largest (the softmax's probability raised to the temperature), then normalised to a largest of 2^14.
Output: the posterior mean of the cells' centres and its covariance, plus cell_m^2 / 12 on each axis (a
cell is a square, not a point).

**Kalman filter.** State x, y, vx, vy. Predict: constant velocity with white acceleration of spectral
density q (m^2/s^3), or with odometry the position moved by it (variance (odo_sigma_frac |odo|)^2 + q dt
each axis) and the velocity set to odo / dt. Update by the fix with the model's covariance as its noise;
the speed is kept at most v_max.

**Outliers and divergence.** A fix is an outlier when its Mahalanobis distance^2 from the prediction
exceeds gate (Kalman), or when the prior's expected likelihood is below exp(-gate / 2) of the likelihood's
largest (grid: the same threshold for a Gaussian); an outlier is not applied (FLAG_OUTLIER: the output is
the prediction). After reinit_after outliers in a row the filter takes the fix alone (FLAG_REINIT: the
first step, and a kidnapped robot). Every output carries FLAG_FILTERED.

Arithmetic: the grid filter in integers (small ints on the board: every product below 2^30), its kernel
from a constant few floats per step; the Kalman filter's 4-state update in floats (a constant few hundred
bytes of boxed floats per step on the board, none kept). Under CPython and the 64-bit unix port both run
in double precision and agree bit for bit; the ESP32's single-precision floats can move a rounding step of
the kernel.
"""

try:  # the host imports this file as magfuse.fw.track, the board as the top-level track
    from .mlpq import EXP2_HI, EXP2_LO, HEAD_CELLS, new_array
    from .wirepos import FLAG_FILTERED, FLAG_OUTLIER, FLAG_REINIT
except ImportError:
    from mlpq import EXP2_HI, EXP2_LO, HEAD_CELLS, new_array
    from wirepos import FLAG_FILTERED, FLAG_OUTLIER, FLAG_REINIT

# temperature, v_max_mps, q, gate, odo_sigma_frac, reinit_after: the artifact's when it has them
DEFAULTS = (1.0, 1.0, 0.05, 13.8, 0.03, 3)
Q = 16384  # the posterior's largest value (2^14); the kernels sum to it
KMAX = 8  # the spread kernel reaches at most this many cells each side
LATTICE_MAX = 1024  # the largest lattice a grid filter takes (6 bytes of heap per lattice cell)
_E2 = 738.6598  # 1024 / (2 ln 2): a Gaussian's exponent u^2 / (2 var) in 1/1024 of a base-2 exponent
_CUT = 16 << 10  # exponents at or beyond 2^-16 give a zero weight


def exp2q(e):
    """2^(-e / 1024) in Q15 for an integer e >= 0 (mlpq's softmax tables); 0 beyond 2^-15."""
    n = e >> 10
    if n > 15:
        return 0
    return ((EXP2_HI[(e >> 5) & 31] * EXP2_LO[e & 31] + 16384) >> 15) >> n


def grid_spec(model):
    """The grid filter's spec of a cells-head mlpq.Model: (cell_m, nx, ny, lattice, centres_cm), the centres
    the cells' centroids in whole centimetres (x, y per cell)."""
    t = model.track
    g = model.grid
    cen = model.centroids
    cm = new_array("h", 2 * model.c)
    for o in range(model.c):
        cm[2 * o] = round(100 * (g[0] + g[2] * cen[2 * o]))
        cm[2 * o + 1] = round(100 * (g[1] + g[3] * cen[2 * o + 1]))
    return (t[7], t[8], t[9], model.lattice, cm)


def params_of(model):
    """The filter parameters of a model's tracking section (model.track)."""
    t = model.track
    return (t[1], t[2], t[3], t[4], t[5], t[6])


def for_model(model):
    """The filter the model's tracking section asks for, or None when it is off."""
    if not model.track[0] & 1:
        return None
    if model.head == HEAD_CELLS:
        return GridFilter(grid_spec(model), params_of(model))
    return KalmanFilter(params_of(model))


def _var(p, dt, odo):
    """The motion's variance per axis (m^2) over dt seconds, and its squared displacement."""
    if odo is None:
        s = p[1] * dt / 2
        return s * s + p[2] * dt
    d2 = odo[0] * odo[0] + odo[1] * odo[1]
    return p[4] * p[4] * d2 + p[2] * dt


class GridFilter:
    def __init__(self, spec, params=DEFAULTS):
        self.cell_m, self.nx, self.ny, self.lattice, self.cm = spec
        n = self.nx * self.ny
        if n > LATTICE_MAX:
            raise ValueError("a grid of " + str(n) + " cells is larger than the filter takes")
        self.c = len(self.lattice)
        self.p = params
        self.tq = round(params[0] * 256)  # the temperature in 1/256
        self.rho = round(2.718281828459045 ** (-params[3] / 2) * 32768)  # the gate's likelihood ratio, Q15
        self.a = new_array("h", n)  # the posterior (then the prior, the x pass) on the lattice
        self.b = new_array("i", n)  # the accumulator of a convolution pass, the update's products
        self.lik = new_array("H", self.c)  # each cell's tempered likelihood, Q15
        self.g = new_array("i", 2 * KMAX + 1)  # the spread kernel
        self.kx = new_array("i", 2 * KMAX + 2)  # the per-axis kernels: spread and shift
        self.ky = new_array("i", 2 * KMAX + 2)
        self.reset()

    def reset(self):
        self.started = False
        self.outliers = 0

    def _kernel(self, k, shift, var):
        """Fill k with the axis kernel (spread var cells^2, then shifted by shift cells); its first
        offset."""
        g = self.g
        if var <= 0.5:
            a = round(8192 * var)
            r = 1
            g[0] = a
            g[1] = Q - 2 * a
            g[2] = a
        else:
            bc = round(_E2 / var)
            r = 1
            while r < KMAX and (r + 1) * (r + 1) * bc < _CUT:
                r += 1
            for u in range(r + 1):
                v = exp2q(u * u * bc) >> 1
                g[r + u] = v
                g[r - u] = v
        s0 = int(shift // 1)
        f = round((shift - s0) * 256)
        if f >= 256:
            s0 += 1
            f = 0
        tot = 0
        for j in range(2 * r + 2):
            v = (256 - f) * g[j] if j <= 2 * r else 0
            if j:
                v += f * g[j - 1]
            v >>= 8
            k[j] = v
            tot += v
        for j in range(2 * r + 2):
            k[j] = (k[j] << 14) // tot
        return s0 - r, 2 * r + 2

    def _pass(self, k, k0, width, along_x):
        """One convolution pass over the lattice: b = a convolved with k (first offset k0) along an axis,
        then a = b >> 14."""
        a, b, nx, ny = self.a, self.b, self.nx, self.ny
        n = nx * ny
        for i in range(n):
            b[i] = 0
        for i in range(n):
            v = a[i]
            if not v:
                continue
            if along_x:
                ix = i % nx
                for j in range(width):
                    t = ix + k0 + j
                    if 0 <= t < nx:
                        b[i - ix + t] += v * k[j]
            else:
                iy = i // nx
                for j in range(width):
                    t = iy + k0 + j
                    if 0 <= t < ny:
                        b[i + (t - iy) * nx] += v * k[j]
        for i in range(n):
            a[i] = b[i] >> 14

    def _likelihood(self, logits):
        """The tempered likelihood of each cell into lik; the largest is 2^15."""
        c, lik, tq = self.c, self.lik, self.tq
        top = logits[0]
        for o in range(1, c):
            if logits[o] > top:
                top = logits[o]
        for o in range(c):
            d = top - logits[o]
            if d > 524288:
                d = 524288
            lik[o] = exp2q((d * tq) >> 8)

    def _restart(self):
        """The posterior from the likelihood alone (the fix by itself)."""
        a, lik, lat = self.a, self.lik, self.lattice
        for i in range(len(a)):
            a[i] = 0
        for o in range(self.c):
            a[lat[o]] = lik[o] >> 1
        self.started = True
        self.outliers = 0

    def step(self, logits, dt_s, odo=None):
        """One fix: see the module docstring. Returns (x_m, y_m, (cov_xx, cov_xy, cov_yy), flags)."""
        self._likelihood(logits)
        flags = FLAG_FILTERED
        if not self.started:
            self._restart()
            return self._moments(flags | FLAG_REINIT)
        cm = self.cell_m
        var = _var(self.p, dt_s, odo) / (cm * cm)
        mx = 0.0 if odo is None else odo[0] / cm
        my = 0.0 if odo is None else odo[1] / cm
        k0, w = self._kernel(self.kx, mx, var)
        self._pass(self.kx, k0, w, True)
        k0, w = self._kernel(self.ky, my, var)
        self._pass(self.ky, k0, w, False)
        a, b, lat, lik = self.a, self.b, self.lattice, self.lik
        top = 0
        sp = su = 0
        for o in range(self.c):
            pr = a[lat[o]]
            u = pr * lik[o]
            b[o] = u
            sp += pr
            su += u >> 15
            if u > top:
                top = u
        while sp >= 32768 or su >= 32768:
            sp >>= 1
            su >>= 1
        if sp == 0 or top == 0 or (su << 15) // sp < self.rho:
            self.outliers += 1
            if sp == 0 or self.outliers >= self.p[5]:
                self._restart()
                return self._moments(flags | FLAG_REINIT)
            flags |= FLAG_OUTLIER
            for o in range(self.c):  # the prior, on the model's cells only
                b[o] = a[lat[o]]
            top = 0
            for o in range(self.c):
                if b[o] > top:
                    top = b[o]
        else:
            self.outliers = 0
        sh = 0
        while (top >> sh) >= 32768:
            sh += 1
        mq = top >> sh
        for i in range(len(a)):
            a[i] = 0
        for o in range(self.c):
            a[lat[o]] = ((b[o] >> sh) << 14) // mq
        return self._moments(flags)

    def _moments(self, flags):
        """The posterior's mean and covariance over the cells' centres, in metres."""
        a, lat, cen = self.a, self.lattice, self.cm
        sp = sxh = sxl = syh = syl = 0
        for o in range(self.c):
            p = a[lat[o]]
            if not p:
                continue
            sp += p
            v = p * cen[2 * o]
            sxh += v >> 14
            sxl += v & 0x3FFF
            v = p * cen[2 * o + 1]
            syh += v >> 14
            syl += v & 0x3FFF
        x = (sxh * 16384.0 + sxl) / sp
        y = (syh * 16384.0 + syl) / sp
        mx = round(x)
        my = round(y)
        s8 = hxx = lxx = hxy = lxy = hyy = lyy = 0
        for o in range(self.c):
            p = a[lat[o]] >> 6
            if not p:
                continue
            s8 += p
            dx = (cen[2 * o] - mx + 5) // 10
            dy = (cen[2 * o + 1] - my + 5) // 10
            dx = 2047 if dx > 2047 else (-2047 if dx < -2047 else dx)
            dy = 2047 if dy > 2047 else (-2047 if dy < -2047 else dy)
            v = p * dx
            w = v * dx
            hxx += w >> 16
            lxx += w & 0xFFFF
            w = v * dy
            hxy += w >> 16
            lxy += w & 0xFFFF
            w = p * dy * dy
            hyy += w >> 16
            lyy += w & 0xFFFF
        cell = self.cell_m * self.cell_m / 12
        return (
            x / 100,
            y / 100,
            (
                (hxx * 65536.0 + lxx) / s8 / 100 + cell,
                (hxy * 65536.0 + lxy) / s8 / 100,
                (hyy * 65536.0 + lyy) / s8 / 100 + cell,
            ),
            flags,
        )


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
        var = _var(p, dt, odo)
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
