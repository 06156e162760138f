"""The position head's field-map grid filter: matching the survey's magnetic map along the track.

f = trackfield.FieldFilter(spec, params, cov)       # spec: the lattice and the map (below); cov: the fix's
use_xy = not f.turned(heading_cdeg, dtheta_mrad)    # the turn rule: Bx, By only without a turn
m = f.measure(x_m, y_m, field_ut, use_xy)           # the fix and its plan-frame field into f.m (floats in)
x, y, cov, flags = f.step(m, dt_s, odo)             # floats, as the POSITION frame takes them
flags = f.run(m, dt_ms, odo_x_mm, odo_y_mm, has_odo)   # the same step, integers only: f.out as tracklattice's
f.turn += dtheta_rad; f.given(field_ut, heading_cdeg)  # the node: its odometry's turn, the fix's field, then
f.run(x_mm, y_mm, cxx, cxy, cyy, dt_ms, odo_x_mm, odo_y_mm, has_odo)   # as track.Tracker runs the Kalman filter

spec = (h_mm, ox_mm, oy_mm, nx, ny, free, fmap, off_nt, scale_nt, sigma_ut, field_temperature): an nx x ny
lattice of squares of h_mm whose first square's lower-left corner is (ox_mm, oy_mm) in the plan; free its
free squares as a bit mask (square i = y nx + x is bit i & 7 of byte i >> 3); fmap the map, int8, three per
free square (Bx, By, Bz in the plan frame, the free squares in order of i), the field off_nt[k] +
scale_nt[k] q in nT (integers); sigma_ut the field's sigma per component (the map's error and the sensor's
noise) and field_temperature the field likelihood's exponent. params = track.DEFAULTS's tuple
(temperature, v_max_mps, q, gate, odo_sigma_frac, reinit_after); cov = (cxx, cxy, cyy) m^2, the model's
error covariance, the fix's Gaussian taken as diag(cxx + |cxy|, cyy + |cxy|) / temperature (a bound above
it, as the Kalman filter takes it). m = [x_mm, y_mm, bx_nt, by_nt, bz_nt, use]: use 3 for all three
components, 1 for Bz alone (the robot turned, or the field is in the sensor frame: turned()), 0 for no field.

One step is tracklattice.Lattice.run() on this lattice (its predict: the shift by odometry and the
separable blur; its gate on the fix's likelihood; its restart; this class gives it the fix's Gaussian as
the likelihood of each square, taken at the square moved by the posterior's offset), then the field's
update: the posterior times the field's likelihood at each free square (a Gaussian in the components used
around the map's value, its exponent cut at the chi-square's 99th percentile of their number, raised to
field_temperature), applied also where the fix was gated out, then the moments. Squares off the free ones
take no likelihood: what the blur puts there is lost. Neither likelihood is stored per square (each is
computed where the step needs it: the heap is the posterior's). Integers only in run(), every value below
2^30 (nx, ny at most SIDE_MAX), nothing allocated per step.
"""

try:  # the host imports this file as magfuse.fw.trackfield, the board as the top-level trackfield
    from .mlpq import new_array
    from .tracklattice import KMAX, Lattice, exp2q
except ImportError:
    from mlpq import new_array
    from tracklattice import KMAX, Lattice, exp2q

SIDE_MAX = 64  # squares per side at most (the moments' sums stay below 2^30)
SQUARES_MAX = 2560  # squares of the lattice at most, free or not (the lab's 60 x 40 at 0.2 m)

TURN_DEG = 5  # a turn since the previous fix beyond this drops Bx, By (the window's samples rotated by one
#               heading are off by a good part of the horizontal field)
_TURN_MRAD = 87  # TURN_DEG in mrad
CUT_CHI2 = (0.0, 6.63, 9.21, 11.34)  # the chi-square's 99th percentile for 0..3 components
_EMAX = 1 << 17  # an exponent beyond any that gives a weight (2^-128)
_L2 = 2.0 * 0.6931471805599453  # 2 ln 2: a Gaussian's u^2 / 2 in base-2 exponent units is u^2 / _L2


def _coef(var16):
    """k and the largest u^2 for (k u u) >> 14, the exponent (1/1024 of a base-2 exponent) of a Gaussian
    of variance var16 at u, both in 1/16 of the unit: k u u stays below 2^29."""
    k = max(1, min(1 << 29, round(16384 * 1024 / (_L2 * var16))))
    return k, (1 << 29) // k


class FieldFilter(Lattice):
    def __init__(self, spec, params, cov):
        h_mm, ox, oy, nx, ny, free, fmap, off, scale, sigma, ftemp = spec
        if not (0 < nx <= SIDE_MAX and 0 < ny <= SIDE_MAX and nx * ny <= SQUARES_MAX):
            raise ValueError(
                "a field map of " + str(nx) + " x " + str(ny) + " squares is larger than the filter takes"
            )
        self.s, self.fx, self.fy, self.nx = 1, nx, ny, nx
        self.p = params
        h = h_mm / 1000
        self.rho = round(2.718281828459045 ** (-params[3] / 2) * 32768)
        self.k_v = round(params[1] / (2 * h) * 256)
        self.k_q = min(65535, round(params[2] * 256 / (h * h) * 1.024))
        self.k_s = round(params[4] * 256)
        self.h16 = h_mm * 16
        self.var_m2 = h * h / 256
        self.ox, self.oy, self.h_mm = ox, oy, h_mm
        self.free, self.map = free, fmap
        n = nx * ny
        self.a = new_array("h", n)
        self.line = new_array("i", max(nx, ny))
        self.g = new_array("i", 2 * KMAX + 1)  # the spread kernel
        self.out = new_array("i", 6)
        self.m = new_array("i", 6)  # measure()'s
        self.ex = new_array("i", nx)  # the fix's exponent along each column, then row, less lo (_likelihood)
        self.ey = new_array("i", ny)
        self.z = self.m  # the measurement of the step in hand (_likelihood)
        t = params[0]
        cv = new_array("i", 4)  # kx, limx, ky, limy: the fix's Gaussian per axis, 1/16 square
        for j in range(2):
            var = (cov[2 * j] + abs(cov[1])) / t / (h * h) * 256
            cv[2 * j], cv[2 * j + 1] = _coef(max(var, 1e-3))
        self.cv = cv
        # the field per component: the map's offset and scale (nT), its weight and limit in 1/16 map steps
        fw = new_array("i", 9)
        for k in range(3):
            fw[3 * k] = off[k]
            fw[3 * k + 1] = scale[k]
            w = _coef((sigma[k] * 1000 * 16 / scale[k]) ** 2 / ftemp)[0] if ftemp > 0 else 0
            fw[3 * k + 2] = w
        self.fw = fw
        self.flim = new_array("i", 3)
        for k in range(3):
            self.flim[k] = (1 << 29) // fw[3 * k + 2] if fw[3 * k + 2] else 0
        self.cut1 = round(ftemp * CUT_CHI2[1] * 1024 / _L2)  # Bz alone
        self.cut3 = round(ftemp * CUT_CHI2[3] * 1024 / _L2)
        self.ft = ftemp > 0
        self.reset()  # and the heading of the previous fix (turned()): none

    def measure(self, x_m, y_m, field_ut, use_xy):
        """The fix (m) and its plan-frame field (uT, or None) into self.m; Bx, By used where use_xy."""
        m = self._put(field_ut, use_xy)
        m[0], m[1] = round(x_m * 1000), round(y_m * 1000)
        return m

    def given(self, field_ut, heading_cdeg):
        """The next fix's field (uT, the window's calibrated mean, or None) and the heading the node had
        (centidegrees, None: none, the field then in the sensor frame) into self.m, the turn rule applied
        with the odometry's heading change summed in self.turn (rad; zeroed): positioning's call before
        track.Tracker.fix, whose run() (the Kalman filter's arguments) takes the fix."""
        use_xy = not self.turned(heading_cdeg, round(self.turn * 1000))
        self.turn = 0.0
        return self._put(field_ut, use_xy)

    def _put(self, field_ut, use_xy):
        m = self.m
        if field_ut is None:
            m[2] = m[3] = m[4] = m[5] = 0
        else:
            m[2], m[3], m[4] = round(field_ut[0] * 1000), round(field_ut[1] * 1000), round(field_ut[2] * 1000)
            m[5] = 3 if use_xy else 1
        return m

    def reset(self):
        Lattice.reset(self)
        self.head = None
        self.turn = 0.0  # the odometry's heading change since the previous fix, rad (given())

    def turned(self, heading_cdeg, dtheta_mrad=0):
        """Whether the robot turned by more than TURN_DEG since the previous call: the heading it was given
        (centidegrees, SET_HEADING; None: not known, which counts as a turn) against the previous call's,
        or its odometry's heading change since then (mrad); keeps the heading for the next call."""
        prev, self.head = self.head, heading_cdeg
        if prev is None or heading_cdeg is None or not (-_TURN_MRAD <= dtheta_mrad <= _TURN_MRAD):
            return True
        d = (heading_cdeg - prev) % 36000
        return min(d, 36000 - d) > TURN_DEG * 100

    def _likelihood(self, m):
        """The fix's Gaussian at the posterior's squares moved by its offset (rx, ry): per column and row its
        exponent into ex, ey, their sum's least over the free squares taken from ex (so that _fine's largest
        is 2^15). Computed where a step needs it, nothing per square is stored."""
        self.z = m
        fx, fy, h = self.fx, self.fy, self.h_mm  # (at most three names at once: a longer tuple allocates)
        cv, ex, ey = self.cv, self.ex, self.ey
        free = self.free
        px = (max(-(1 << 20), min(m[0] - self.ox, 1 << 20)) << 4) // h - (self.rx >> 4)  # 1/16 square
        py = (max(-(1 << 20), min(m[1] - self.oy, 1 << 20)) << 4) // h - (self.ry >> 4)
        for x in range(fx):
            u = min(abs((x << 4) + 8 - px), 1 << 14)
            ex[x] = (cv[0] * u * u) >> 14 if u * u < cv[1] else _EMAX
        for y in range(fy):
            u = min(abs((y << 4) + 8 - py), 1 << 14)
            ey[y] = (cv[2] * u * u) >> 14 if u * u < cv[3] else _EMAX
        lo = 2 * _EMAX
        i = 0
        for y in range(fy):
            for x in range(fx):
                if (free[i >> 3] >> (i & 7)) & 1 and ex[x] + ey[y] < lo:
                    lo = ex[x] + ey[y]
                i += 1
        for x in range(fx):
            ex[x] -= lo

    def _fine(self, x, y):
        """The fix's likelihood at square (x, y) moved by the offset, Q15 (0 off the free squares)."""
        if x < 0 or y < 0 or x >= self.fx or y >= self.fy:
            return 0
        i = y * self.fx + x
        if not (self.free[i >> 3] >> (i & 7)) & 1:
            return 0
        e = self.ex[x] + self.ey[y]
        return exp2q(e) if e >= 0 else 32768

    def _at(self, x, y):
        return self._fine(x, y)  # the offset is in ex, ey already: no interpolation

    def _restart(self):
        """The posterior from the fix alone, its offset zeroed (the fix's Gaussian taken again at it)."""
        if self.rx or self.ry:
            self.rx = self.ry = 0
            self._likelihood(self.z)
        Lattice._restart(self)

    def _field(self, m, d):
        """The field's update of the posterior a: d 0, the largest of each free square's posterior times the
        field's likelihood there (Q15), 0 where m has no field or none has a field's weight; d > 0, each
        such product divided by d into a, 0 off the free squares. The map is the square's own value: the
        posterior's offset (under half a square) is not interpolated."""
        use = m[5]
        if not use or not self.ft:
            return 0
        fw, lim, fmap = self.fw, self.flim, self.map
        free, a = self.free, self.a
        k0 = 0 if use == 3 else 2
        cut = self.cut3 if use == 3 else self.cut1
        b0 = ((max(-(1 << 20), min(m[2] - fw[0], 1 << 20))) << 4) // fw[1]  # 1/16 map step
        b1 = ((max(-(1 << 20), min(m[3] - fw[3], 1 << 20))) << 4) // fw[4]
        b2 = ((max(-(1 << 20), min(m[4] - fw[6], 1 << 20))) << 4) // fw[7]
        top = 0
        j = 0  # the free square's place in the map
        for i in range(self.fx * self.fy):
            if not (free[i >> 3] >> (i & 7)) & 1:
                if d:  # off the free squares: no field, no weight
                    a[i] = 0
                continue
            p = a[i]
            if p:
                e = 0
                for k in range(k0, 3):
                    u = (fmap[3 * j + k] << 4) - (b0 if k == 0 else b1 if k == 1 else b2)
                    u = min(abs(u), 1 << 14)
                    e += (fw[3 * k + 2] * u * u) >> 14 if u * u < lim[k] else _EMAX
                p *= exp2q(e if e < cut else cut)
                if d:
                    a[i] = p // d
                elif p > top:
                    top = p
            j += 1
        return top

    def _moments(self, flags):
        return flags  # Lattice.run's own call: run() takes the moments after the field's update

    def run(self, a, b, c, d, e, dt_ms=None, ox_mm=0, oy_mm=0, has_odo=False):
        """One fix in integers, the result in self.out; returns its flags. run(m, dt_ms, odo_x_mm, odo_y_mm,
        has_odo): m as measure() fills it, the milliseconds since the previous fix and the odometry since it
        (mm, plan frame; has_odo False: none), as Lattice.run and step() call it. run(x_mm, y_mm, cxx,
        cxy, cyy, dt_ms, odo_x_mm, odo_y_mm, has_odo): the Kalman filter's arguments, as track.Tracker.fix
        gives them, the field given() before (the covariance is the constructor's: the model's)."""
        if dt_ms is None:
            return self._run(a, b, c, d, e)
        m = self.m
        m[0], m[1] = a, b
        return self._run(m, dt_ms, ox_mm, oy_mm, has_odo)

    def _run(self, m, dt_ms, ox_mm, oy_mm, has_odo):
        flags = Lattice.run(self, m, dt_ms, ox_mm, oy_mm, has_odo)
        top = self._field(m, 0)
        if top:  # else (no square the posterior holds has a field's weight) the field is not applied
            self._field(m, (top + 16383) >> 14)  # the product's largest to (at most) 2^14
        return Lattice._moments(self, flags)
