"""The lattice filter both grid filters build on: a posterior over the squares of a lattice, its predict
(the shift by odometry and the separable blur of a bounded random walk), its gate on the fix's
likelihood, its restart from the fix alone, and its moments. A subclass makes the lattice and its arrays
and gives each square's likelihood: _likelihood(z) takes the fix (after the predict, so that it may
depend on the posterior's offset rx, ry), _fine(x, y) is the likelihood of square (x, y) in Q15 (its
largest 2^15) and _at(x, y) that of the posterior's square x, y moved by the offset (bilinear between
squares here). trackgrid.GridFilter gives the cells head's, trackfield.FieldFilter the position head's
fix and the field map's. A module of its own so that a node with the field filter holds none of the cells
head's code.

f.run(z, dt_ms, odo_x_mm, odo_y_mm, has_odo)   # integers only: f.out = x_mm, y_mm, vxx, vxy, vyy, flags
x, y, cov, flags = f.step(z, dt_s, odo)       # the same in floats, as the POSITION frame takes them

run() allocates nothing on the board: every array is made in the subclass's constructor, and a step
computes in small integers only (every intermediate below 2^30 for steps of at most MAX_DT_MS and
MAX_ODO_MM). The subclass's constructor sets s (squares per cell side; 1 for the field filter), fx, fy
(the lattice), p (track.DEFAULTS's tuple), rho, k_v, k_q, k_s, h16, var_m2, ox, oy and the arrays a
(int16, the posterior), line (int32, max(fx, fy)), g (int32, 2 KMAX + 1) and out (int32, 6).
"""

# pyright: reportAttributeAccessIssue=false
# (the attributes are the subclass's, its constructor's: none is declared here, which would cost the board heap)

try:  # the host imports this file as magfuse.fw.tracklattice, the board as the top-level tracklattice
    from .mlpq import EXP2_HI, EXP2_LO
    from .wirepos import FLAG_FILTERED, FLAG_OUTLIER, FLAG_REINIT
except ImportError:
    from mlpq import EXP2_HI, EXP2_LO
    from wirepos import FLAG_FILTERED, FLAG_OUTLIER, FLAG_REINIT

Q = 16384  # the posterior's largest value (2^14); the kernels sum to it
KMAX = 8  # the spread kernel reaches at most this many squares each side
MAX_DT_MS = 10000  # a step's motion is that of at most 10 s
MAX_ODO_MM = 20000  # and odometry of at most 20 m per axis
_E2 = 189097  # 256 * 1024 / (2 ln 2): a Gaussian's exponent u^2 / (2 var) in 1/1024 of a base-2 exponent,
#               var in 1/256 of a square^2
_CUT = 16 << 10  # exponents at or beyond 2^-16 give a zero weight
_SPREAD_MAX = 16383  # a step's spread (1/256 square, 1 sigma) is kept below 64 squares: its square < 2^28


def exp2q(e):
    """2^(-e / 1024) in Q15 for an integer e >= 0 (mlpq's softmax tables); 0 beyond 2^-15."""
    n = e >> 10
    if n > 15:
        return 0
    # (hi lo + 2^14) >> 15 without the product's 2^30 (beyond a 32-bit board's small integers): lo >= 2^14
    hi = EXP2_HI[(e >> 5) & 31]
    return (((hi * (EXP2_LO[e & 31] - 16384) + ((1 + (hi & 1)) << 14)) >> 15) + (hi >> 1)) >> n


class Lattice:
    def reset(self):
        self.started = False
        self.outliers = 0
        self.rx = self.ry = 0  # the posterior's offset from the lattice, 1/256 square (|r| <= 128)

    def _kernel(self, var):
        """Fill g with the spread kernel of variance var (1/256 square^2), summing to 2^14; its radius."""
        g = self.g
        if var <= 128:
            a = var << 5
            g[0] = a
            g[1] = Q - 2 * a
            g[2] = a
            r = 1
        else:
            bc = (_E2 + (var >> 1)) // var
            r = 1
            while r < KMAX and (r + 1) * (r + 1) * bc < _CUT:
                r += 1
            for u in range(r + 1):
                v = exp2q(u * u * bc)
                g[r + u] = v
                g[r - u] = v
        tot = 0
        for j in range(2 * r + 1):
            tot += g[j]
        for j in range(2 * r + 1):
            g[j] = (g[j] << 14) // tot
        return r

    def _pass(self, r, along_x):
        """One convolution pass of the posterior with g (radius r) along an axis, in place, row by row."""
        a, g, line = self.a, self.g, self.line  # (at most three names at once: a longer tuple allocates)
        fx = self.fx
        if along_x:
            n, m = fx, self.fy
            step, stride = 1, fx
        else:
            n, m = self.fy, fx
            step, stride = fx, 1
        for k in range(m):
            base = k * stride
            for i in range(n):
                line[i] = 0
            for i in range(n):
                v = a[base + i * step]
                if not v:
                    continue
                for j in range(2 * r + 1):
                    t = i + j - r
                    if 0 <= t < n:
                        line[t] += v * g[j]
            for i in range(n):
                a[base + i * step] = line[i] >> 14

    def _shift(self, sx, sy):
        """Move the posterior by whole squares (sx, sy), in place; what leaves the lattice is lost."""
        a, fx, fy = self.a, self.fx, self.fy
        for yy in range(fy):
            y = fy - 1 - yy if sy > 0 else yy
            for xx in range(fx):
                x = fx - 1 - xx if sx > 0 else xx
                u, w = x - sx, y - sy
                a[y * fx + x] = a[w * fx + u] if 0 <= u < fx and 0 <= w < fy else 0

    def _at(self, x, y):
        """The likelihood at square (x, y) moved by the posterior's offset: bilinear between squares, Q15."""
        rx, ry = self.rx, self.ry
        if not rx and not ry:  # no offset (no odometry yet): the square's own
            return self._fine(x, y)
        x1 = x + 1 if rx >= 0 else x - 1
        y1 = y + 1 if ry >= 0 else y - 1
        wx = rx if rx >= 0 else -rx
        wy = ry if ry >= 0 else -ry
        u = ((256 - wx) * self._fine(x, y) + wx * self._fine(x1, y)) >> 8
        v = ((256 - wx) * self._fine(x, y1) + wx * self._fine(x1, y1)) >> 8
        return ((256 - wy) * u + wy * v) >> 8

    def _restart(self):
        """The posterior from the likelihood alone (the fix by itself)."""
        self.rx = self.ry = 0
        a, fx = self.a, self.fx
        for y in range(self.fy):
            for x in range(fx):
                a[y * fx + x] = self._fine(x, y) >> 1
        self.started = True
        self.outliers = 0

    def step(self, z, dt_s, odo=None):
        """One fix (see the module docstring of track.py): (x_m, y_m, (cov_xx, cov_xy, cov_yy), flags)."""
        if odo is None:
            self.run(z, round(dt_s * 1000), 0, 0, False)
        else:
            self.run(z, round(dt_s * 1000), round(odo[0] * 1000), round(odo[1] * 1000), True)
        return self.result()

    def result(self):
        """The last run()'s out in floats: (x_m, y_m, (cov_xx, cov_xy, cov_yy) m^2, flags)."""
        o, k = self.out, self.var_m2
        return o[0] / 1000, o[1] / 1000, (o[2] * k, o[3] * k, o[4] * k), o[5]

    def run(self, z, dt_ms, ox_mm, oy_mm, has_odo):
        """One fix in integers: z what the subclass's _likelihood takes (the cells' logits, the field
        filter's measurement), the milliseconds since the previous fix and the odometry since it (mm, plan
        frame; has_odo False: none). The result in self.out; returns its flags."""
        flags = FLAG_FILTERED
        if not self.started:
            self._likelihood(z)
            self._restart()
            return self._moments(flags | FLAG_REINIT)
        dt = min(dt_ms, MAX_DT_MS) if dt_ms > 0 else 0
        var = (dt * self.k_q) >> 10
        if has_odo:
            # 1/256 square, rounded to the nearest (a bias of a rounding step a fix would add up)
            dx = (((max(-MAX_ODO_MM, min(ox_mm, MAX_ODO_MM)) << 13) // self.h16) + 1) >> 1
            dy = (((max(-MAX_ODO_MM, min(oy_mm, MAX_ODO_MM)) << 13) // self.h16) + 1) >> 1
            ex = min(_SPREAD_MAX, (abs(dx) * self.k_s) >> 8)
            ey = min(_SPREAD_MAX, (abs(dy) * self.k_s) >> 8)
            var += (ex * ex + ey * ey) >> 8
            rx, ry = self.rx + dx, self.ry + dy
            sx, sy = (rx + 128) >> 8, (ry + 128) >> 8
            self.rx, self.ry = rx - (sx << 8), ry - (sy << 8)
            if sx or sy:
                self._shift(sx, sy)
        else:
            s = min(_SPREAD_MAX, (dt * self.k_v) // 1000)
            var += (s * s) >> 8
        r = self._kernel(var)
        self._pass(r, True)
        self._pass(r, False)
        self._likelihood(z)
        a, fx = self.a, self.fx
        top = sp = su = 0
        for y in range(self.fy):
            for x in range(fx):
                pr = a[y * fx + x]
                if not pr:
                    continue
                u = pr * self._at(x, y)
                sp += pr
                su += u >> 15
                if u > top:
                    top = u
        while sp >= 32768 or su >= 32768:
            sp >>= 1
            su >>= 1
        use = True
        if sp == 0 or top == 0 or (su << 15) // sp < self.rho:
            self.outliers += 1
            if sp == 0 or self.outliers >= self.p[5]:
                self._restart()
                return self._moments(flags | FLAG_REINIT)
            flags |= FLAG_OUTLIER
            use = False  # the prediction stands
            top = 0
            for i in range(len(a)):
                if a[i] > top:
                    top = a[i]
        else:
            self.outliers = 0
        sh = 0
        while (top >> sh) >= 32768:
            sh += 1
        mq = top >> sh
        for y in range(self.fy):
            for x in range(fx):
                i = y * fx + x
                u = a[i]
                if u and use:
                    u *= self._at(x, y)
                a[i] = ((u >> sh) << 14) // mq
        return self._moments(flags)

    def _moments(self, flags):
        """The posterior's mean (mm) and covariance (1/256 square^2, plus a square's own 1/12) into out."""
        a, fx, fy = self.a, self.fx, self.fy
        sp = sx = sy = 0
        for y in range(fy):
            for x in range(fx):
                p = a[y * fx + x] >> 6
                if p:
                    sp += p
                    sx += p * x
                    sy += p * y
        mx = (sx // sp) * 256 + ((sx % sp) << 8) // sp + 128  # 1/256 square
        my = (sy // sp) * 256 + ((sy % sp) << 8) // sp + 128
        hxx = lxx = hxy = lxy = hyy = lyy = 0
        for y in range(fy):
            dy = ((y << 8) + 128 - my) >> 4  # 1/16 square
            for x in range(fx):
                p = a[y * fx + x] >> 6
                if not p:
                    continue
                dx = ((x << 8) + 128 - mx) >> 4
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
        o = self.out
        o[0] = self.ox + (((mx + self.rx) * self.h16) >> 12)
        o[1] = self.oy + (((my + self.ry) * self.h16) >> 12)
        o[2] = _ratio(hxx, lxx, sp) + 21  # a square's own variance, 1/12 square^2
        o[3] = _ratio(hxy, lxy, sp)
        o[4] = _ratio(hyy, lyy, sp) + 21
        o[5] = flags
        return flags


def _ratio(hi, lo, sp):
    """(hi 2^16 + lo) / sp rounded down, within small integers."""
    while hi >= 8192 or hi < -8192 or lo >= 1 << 27:
        lo = ((hi & 1) << 15) + (lo >> 1)
        hi >>= 1
        sp >>= 1
    return ((hi << 16) + lo) // sp if sp else 0
