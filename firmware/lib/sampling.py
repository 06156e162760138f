"""The averaging rule: one survey point's raw samples in, the integers the FINGERPRINT message carries out.

    import hmc5883l, sampling
    sampling.rssi_stats([-70, -71, -71, -71])        # (4, -708, 5): mean -70.75 dBm, std 0.5 dB
    sampling.mag_stats([(100, -200, 50), (hmc5883l.OVERFLOW, 0, 0)], 1)
    # (1, (9174, -18349, 4587), (0, 0, 0), True): gain 1 = 1090 LSB/gauss, the overflowed sample is skipped

Integer arithmetic only (no float anywhere), so MicroPython on the ESP32 (single-precision floats) and
CPython on the host give the same result bit for bit; tests/vectors/wire.json holds the golden cases.

Rounding (docs/protocol.md, "Averaging rule"):
* a mean is rounded to the nearest integer, halves away from zero (-702.5 -> -703, 702.5 -> 703), so the
  rule is odd-symmetric: negating every sample negates the mean;
* a spread is the sample standard deviation (divisor n - 1; 0 when n < 2), rounded to nearest with halves
  up (it is never negative), computed exactly through an integer square root.

Calibrated and world-frame samples (docs/calibration.md) follow the same rule: the board's calibration
m = M (B - b) and the heading rotation are turned into integers once (`calibration`, in calibq, loaded for
the call; `cos_sin_cdeg`), each
sample is corrected exactly in integers, and the mean and spread are rounded once from the exact result:

    cal = sampling.calibration([1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [14.0, -9.5, 6.0])  # M = A^-1, b in uT
    sampling.mag_stats(raw, 1, cal, sampling.cos_sin_cdeg(9000))   # heading 90 deg: world frame

This module imports only the HMC5883L's units from the driver (hmc5883l: GAIN_LSB_PER_GAUSS,
NT_PER_GAUSS, OVERFLOW), and calibq for a calibration, so on the board it is the top-level `sampling` and
on the host `magfuse.fw.sampling`; wire.py does not depend on it.
"""

try:  # the host imports this file as magfuse.fw.sampling, the board as the top-level sampling
    from .hmc5883l import GAIN_LSB_PER_GAUSS, NT_PER_GAUSS, OVERFLOW
except ImportError:
    from hmc5883l import GAIN_LSB_PER_GAUSS, NT_PER_GAUSS, OVERFLOW


def div_round(num, den):
    """num / den rounded to the nearest integer, halves away from zero (den > 0)."""
    if num >= 0:
        return (2 * num + den) // (2 * den)
    return -((-2 * num + den) // (2 * den))


def isqrt(n):
    """floor(sqrt(n)) for an int n >= 0, by Newton's method on integers."""
    if n < 0:
        raise ValueError("isqrt of a negative number")
    if n == 0:
        return 0
    # Start above the root: 2**ceil(bits / 2) >= sqrt(n); from there Newton's iterates fall to the floor.
    x = 1
    m = n
    while m:
        m >>= 2
        x <<= 1
    while True:
        y = (x + n // x) >> 1
        if y >= x:
            return x
        x = y


def sqrt_round(num, den):
    """sqrt(num / den) rounded to the nearest integer, halves up (num >= 0, den > 0).

    r is the answer iff r - 1/2 <= sqrt(num/den) < r + 1/2, i.e. 2r - 1 <= sqrt(4 num / den) < 2r + 1; with
    m = floor(sqrt(4 num / den)) = isqrt(4 num // den) that gives r = (m + 1) // 2.
    """
    return (isqrt(4 * num // den) + 1) // 2


def rssi_stats(samples):
    """RSSI samples (int dBm) -> (n, mean_ddbm, spread_ddb); mean_ddbm is None when n == 0.

    mean_ddbm = round(10 * sum / n); spread_ddb = round(10 * sample std).
    """
    n = 0
    s = 0
    ss = 0
    for v in samples:
        v = int(v)
        n += 1
        s += v
        ss += v * v
    if n == 0:
        return 0, None, 0
    mean = div_round(10 * s, n)
    # var = (n * ss - s * s) / (n * (n - 1)) dB^2; in (0.1 dB)^2 that is 100 times as much.
    spread = sqrt_round(100 * (n * ss - s * s), n * (n - 1)) if n > 1 else 0
    return n, mean, spread


def counts_to_nt(counts, gain):
    """One raw count value at CRB gain code `gain` -> nanotesla, rounded as a mean is."""
    return div_round(int(counts) * NT_PER_GAUSS, GAIN_LSB_PER_GAUSS[gain])


def mag_stats(raw, gain, cal=None, rot=None):
    """Raw (x, y, z) counts at gain code 0..7 -> (n_valid, mean_nt, spread_nt, overflow).

    A sample with any axis at OVERFLOW is left out of the mean and spread (it is not valid) and sets overflow.
    mean_nt is an (x, y, z) tuple of ints in nT, None when no sample is valid; spread_nt is (x, y, z) in nT,
    the sample std (0 when fewer than two samples are valid). Both are rounded once, from the exact rational
    value: mean = round(sum * 100000 / (n * lsb)), spread = round(sqrt(var_counts) * 100000 / lsb).

    cal (from calibration()) corrects every valid sample first, m = M (B - b); rot (from cos_sin_cdeg(),
    needs cal) then turns it into the world frame, w = Rz(heading) m. The statistics are those of the
    corrected samples, held exactly as v = mq . (c * 100000 - bq * lsb) in units of 2**-20 / lsb nT
    (with rot: 2**-50 / lsb nT) and rounded once, as for raw samples.
    """
    if gain < 0 or gain > 7:
        raise ValueError("gain code must be 0..7")
    if rot is not None and cal is None:
        raise ValueError("a world-frame rotation needs a calibration")
    lsb = GAIN_LSB_PER_GAUSS[gain]
    if cal is None:  # a sample in units of 1 / lsb nT: c * 100000
        return _moments(raw, (0, 0, 0), None, None, lsb)
    mq, bq = cal
    unit = lsb << (CAL_FRAC_BITS + (ROT_FRAC_BITS if rot is not None else 0))
    return _moments(raw, (bq[0] * lsb, bq[1] * lsb, bq[2] * lsb), mq, rot, unit)


def _moments(raw, d, mq, rot, unit):
    """(n_valid, mean, spread, overflow) of the valid samples: exact integer sums, each result rounded once
    after dividing by `unit`.

    Each valid sample of counts c becomes e = c * 100000 - d; with mq (a calibration's M in 2**-20 units)
    v = mq . e, else v = e; with rot = (C, S) then the world-frame (C vx - S vy, S vx + C vy, vz * 2**30).
    """
    d0 = d[0]
    d1 = d[1]
    d2 = d[2]
    n = 0
    sx = sy = sz = 0
    qx = qy = qz = 0
    overflow = False
    for sample in raw:
        x = int(sample[0])
        y = int(sample[1])
        z = int(sample[2])
        if x == OVERFLOW or y == OVERFLOW or z == OVERFLOW:
            overflow = True
            continue
        vx = x * NT_PER_GAUSS - d0
        vy = y * NT_PER_GAUSS - d1
        vz = z * NT_PER_GAUSS - d2
        if mq is not None:
            vx, vy, vz = (
                mq[0] * vx + mq[1] * vy + mq[2] * vz,
                mq[3] * vx + mq[4] * vy + mq[5] * vz,
                mq[6] * vx + mq[7] * vy + mq[8] * vz,
            )
        if rot is not None:
            c = rot[0]
            s = rot[1]
            vx, vy, vz = c * vx - s * vy, s * vx + c * vy, vz << ROT_FRAC_BITS
        n += 1
        sx += vx
        sy += vy
        sz += vz
        qx += vx * vx
        qy += vy * vy
        qz += vz * vz
    if n == 0:
        return 0, None, (0, 0, 0), overflow
    den = n * unit
    mean = (div_round(sx, den), div_round(sy, den), div_round(sz, den))
    if n < 2:
        return n, mean, (0, 0, 0), overflow
    # std^2 = (n q - s^2) / (n (n - 1)) / unit^2: one exact fraction per axis.
    den = n * (n - 1) * unit * unit
    spread = (
        sqrt_round(n * qx - sx * sx, den),
        sqrt_round(n * qy - sy * sy, den),
        sqrt_round(n * qz - sz * sz, den),
    )
    return n, mean, spread, overflow


# ----------------------------------------------------------------------- calibration and heading

CAL_FRAC_BITS = 20  # M is held in units of 2**-20 (about 1e-6); b in whole nT
ROT_FRAC_BITS = 30  # cos and sin of the heading in units of 2**-30
HEADING_UNITS = 36000  # a heading is in centidegrees, 0..35999
_PI_Q62 = 14488038916154245685  # round(pi * 2**62)
_Q62 = 1 << 62


def calibration(m, b_ut):
    """The board's integer calibration (mq, bq) from M = A^-1 (9 numbers, row-major) and b (3, uT):
    calibq.calibration, whose checks and exact float32 arithmetic are loaded for the call (SET_CALIBRATION
    and calib.json at boot come through nodecmd, which lets them go after), so the node does not hold
    their code beside its model. ValueError, one sentence, for a calibration the board refuses."""
    try:  # the host imports this file as magfuse.fw.sampling, the board as the top-level sampling
        from . import calibq
    except ImportError:
        import calibq
    return calibq.calibration(m, b_ut)


def _series(x, sine):
    # sin or cos of x (Q62 radians, 0 <= x <= pi/4) in Q62, by its Taylor series in integers.
    x2 = (x * x) >> 62
    term = x if sine else _Q62
    total = term
    k = 1 if sine else 0
    neg = True
    while term:
        term = ((term * x2) >> 62) // ((k + 1) * (k + 2))
        k += 2
        total = total - term if neg else total + term
        neg = not neg
    return total


def _q30(v):
    return (v + (1 << 31)) >> 32


def cos_sin_cdeg(cdeg):
    """(round(cos h * 2**30), round(sin h * 2**30)) for a heading h in centidegrees 0..35999, in integers.

    Exact at the quarter turns (9000 gives (0, 2**30)), and the same bits under every interpreter.
    """
    if type(cdeg) is not int or cdeg < 0 or cdeg >= HEADING_UNITS:
        raise ValueError("heading must be an int in 0..35999 centidegrees")
    q = cdeg // 9000
    r = cdeg - 9000 * q
    if r <= 4500:
        x = r * _PI_Q62 // 18000
        c, s = _q30(_series(x, False)), _q30(_series(x, True))
    else:
        x = (9000 - r) * _PI_Q62 // 18000
        c, s = _q30(_series(x, True)), _q30(_series(x, False))
    if q == 0:
        return c, s
    if q == 1:
        return -s, c
    if q == 2:
        return -c, -s
    return s, -c


def anchor_record(anchor_id, samples):
    """The FINGERPRINT `anchors` entry for one anchor: its raw samples plus their statistics."""
    n, mean, spread = rssi_stats(samples)
    return {
        "id": anchor_id,
        "n": n,
        "samples": [int(v) for v in samples],
        "mean_ddbm": mean,
        "spread_ddb": spread,
    }


def mag_record(raw, gain, cal=None, rot=None):
    """The FINGERPRINT `mag` block for raw counts at gain code `gain`; `raw` always stays uncorrected.

    Without cal: body frame, uncalibrated. With cal (calibration()): corrected, `calibrated` set. With rot
    as well (cos_sin_cdeg()): rotated into the plan's frame, `world_frame` set.
    """
    n, mean, spread, overflow = mag_stats(raw, gain, cal, rot)
    return {
        "n": n,
        "gain": gain,
        "raw": [(int(s[0]), int(s[1]), int(s[2])) for s in raw],
        "mean_nt": mean,
        "spread_nt": spread,
        "overflow": overflow,
        "calibrated": cal is not None,
        "world_frame": rot is not None,
    }
