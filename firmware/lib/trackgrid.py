"""The cells head's grid (HMM forward) filter: see track.py, whose for_model() makes it.

g = trackgrid.GridFilter(trackgrid.grid_spec(model), track.params_of(model))
x, y, cov, flags = g.step(model.cell_logits(), dt_s, odo)
"""

try:  # the host imports this file as magfuse.fw.trackgrid, the board as the top-level trackgrid
    from .mlpq import EXP2_HI, EXP2_LO, new_array
    from .track import DEFAULTS, LATTICE_MAX, motion_var
    from .wirepos import FLAG_FILTERED, FLAG_OUTLIER, FLAG_REINIT
except ImportError:
    from mlpq import EXP2_HI, EXP2_LO, new_array
    from track import DEFAULTS, LATTICE_MAX, motion_var
    from wirepos import FLAG_FILTERED, FLAG_OUTLIER, FLAG_REINIT

Q = 16384  # the posterior's largest value (2^14); the kernels sum to it
KMAX = 8  # the spread kernel reaches at most this many cells each side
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
    return (t[6], t[7], t[8], model.track[9], cm)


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
        var = motion_var(self.p, dt_s, odo) / (cm * cm)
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
