"""A magnetometer calibration as the board holds it: M = A^-1 and b, checked and turned into integers exactly
from their float32 values (docs/calibration.md). Reached through sampling.calibration, which imports this
module for the call: the node needs it only for SET_CALIBRATION and calib.json at boot (nodecmd), and lets
it go after, so its code does not hold heap beside the model.
"""

import struct

try:  # the host imports this file as magfuse.fw.calibq, the board as the top-level calibq
    from .sampling import CAL_FRAC_BITS, div_round
except ImportError:
    from sampling import CAL_FRAC_BITS, div_round

MAX_M = 100.0  # |M[i][j]| at most this
MAX_B_UT = 1000.0  # |b[i]| at most this, uT (the HMC5883L's widest range is +-810 uT)
MIN_DET_INV = 1000  # det(M) must exceed 1 / MIN_DET_INV: not singular, not a mirror
_INF = float("inf")


def float32_exact(v):
    """(num, exp): the float32 nearest v is exactly num * 2**exp (num a signed int); None if inf or NaN.

    Integer-only from the IEEE 754 bits, so a float received as float32 gives the same pair on a board
    with single-precision floats and on a host with doubles.
    """
    bits = struct.unpack("<I", struct.pack("<f", v))[0]
    e = (bits >> 23) & 0xFF
    f = bits & 0x7FFFFF
    if e == 0xFF:
        return None
    if e == 0:
        num, exp = f, -149  # subnormal
    else:
        num, exp = f | 0x800000, e - 150
    return (-num if bits >> 31 else num), exp


def _scaled(num, exp, mul, shift):
    # round(num * 2**exp * mul * 2**shift), halves away from zero, in integers.
    k = exp + shift
    if k >= 0:
        return (num * mul) << k
    return div_round(num * mul, 1 << -k)


def _checked(v, limit, where, unit):
    # The exact float32 (num, exp) of one calibration number, or ValueError saying what is wrong with it.
    if type(v) is not float and type(v) is not int:
        raise ValueError(where + " is not a number")
    if v != v or v == _INF or v == -_INF:
        raise ValueError(where + " is not a finite number")
    if v > limit or v < -limit:
        raise ValueError(
            where + " = " + str(v) + unit + " is outside -" + str(int(limit)) + ".." + str(int(limit)) + unit
        )
    p = float32_exact(v)
    if p is None:  # pragma: no cover - a finite value within the limits always fits a float32
        raise ValueError(where + " is not a finite number")
    return p


def det3(q):
    """Determinant of a 3 x 3 matrix given as 9 numbers, row-major (exact for ints)."""
    return (
        q[0] * (q[4] * q[8] - q[5] * q[7])
        - q[1] * (q[3] * q[8] - q[5] * q[6])
        + q[2] * (q[3] * q[7] - q[4] * q[6])
    )


def calibration(m, b_ut):
    """The board's integer calibration (mq, bq) from M = A^-1 (9 numbers, row-major) and b (3, uT).

    mq[k] = round(M[k] * 2**20) and bq[i] = round(b[i] * 1000) nT, computed exactly from the float32 values
    (the values SET_CALIBRATION carries). ValueError, with one sentence saying what is wrong, when a value
    is not finite, |M[i][j]| > 100, |b[i]| > 1000 uT, or det(M) <= 0.001 (singular, or a mirror image).
    """
    if len(m) != 9 or len(b_ut) != 3:
        raise ValueError("a calibration is 9 numbers of M and 3 of b")
    mq = []
    for k in range(9):
        p = _checked(m[k], MAX_M, "M[" + str(k // 3) + "][" + str(k % 3) + "]", "")
        mq.append(_scaled(p[0], p[1], 1, CAL_FRAC_BITS))
    bq = []
    for i in range(3):
        p = _checked(b_ut[i], MAX_B_UT, "b[" + str(i) + "]", " uT")
        bq.append(_scaled(p[0], p[1], 1000, 0))
    d = det3(mq)
    if d * MIN_DET_INV <= 1 << (3 * CAL_FRAC_BITS):
        raise ValueError(
            "M is singular or mirrors the field (det "
            + str(d / (1 << (3 * CAL_FRAC_BITS)))
            + "); a calibration fit gives det(M) > 0.001"
        )
    return tuple(mq), tuple(bq)
