"""The averaging rule: one survey point's raw samples in, the integers the FINGERPRINT message carries out.

    import sampling
    sampling.rssi_stats([-70, -71, -71, -71])        # (4, -708, 5): mean -70.75 dBm, std 0.5 dB
    sampling.mag_stats([(100, -200, 50), (-4096, 0, 0)], 1)
    # (1, (9174, -18349, 4587), (0, 0, 0), True): gain 1 = 1090 LSB/gauss, the overflowed sample is skipped

Integer arithmetic only (no float anywhere), so MicroPython on the ESP32 (single-precision floats) and
CPython on the host give the same result bit for bit; tests/vectors/wire.json holds the golden cases.

Rounding (docs/protocol.md, "Averaging rule"):
* a mean is rounded to the nearest integer, halves away from zero (-702.5 -> -703, 702.5 -> 703), so the
  rule is odd-symmetric: negating every sample negates the mean;
* a spread is the sample standard deviation (divisor n - 1; 0 when n < 2), rounded to nearest with halves
  up (it is never negative), computed exactly through an integer square root.

This module imports nothing, so on the board it is the top-level `sampling` and on the host
`magfuse.fw.sampling`; wire.py does not depend on it.
"""

# HMC5883L CRB gain code GN2..GN0 -> LSB per gauss (datasheet Table 9).
GAIN_LSB_PER_GAUSS = (1370, 1090, 820, 660, 440, 390, 330, 230)
NT_PER_GAUSS = 100000  # 1 gauss = 100 uT = 100000 nT
# A data register reads -4096 on ADC overflow or underflow (datasheet, "Data Output X Registers").
OVERFLOW = -4096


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


def mag_stats(raw, gain):
    """Raw (x, y, z) counts at gain code 0..7 -> (n_valid, mean_nt, spread_nt, overflow).

    A sample with any axis at -4096 is left out of the mean and spread (it is not valid) and sets overflow.
    mean_nt is an (x, y, z) tuple of ints in nT, None when no sample is valid; spread_nt is (x, y, z) in nT,
    the sample std (0 when fewer than two samples are valid). Both are rounded once, from the exact rational
    value: mean = round(sum * 100000 / (n * lsb)), spread = round(sqrt(var_counts) * 100000 / lsb).
    """
    if gain < 0 or gain > 7:
        raise ValueError("gain code must be 0..7")
    lsb = GAIN_LSB_PER_GAUSS[gain]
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
        n += 1
        sx += x
        sy += y
        sz += z
        qx += x * x
        qy += y * y
        qz += z * z
    if n == 0:
        return 0, None, (0, 0, 0), overflow
    den = n * lsb
    mean = (
        div_round(sx * NT_PER_GAUSS, den),
        div_round(sy * NT_PER_GAUSS, den),
        div_round(sz * NT_PER_GAUSS, den),
    )
    if n < 2:
        return n, mean, (0, 0, 0), overflow
    # std_nt^2 = (n q - s^2) / (n (n - 1)) * (100000 / lsb)^2: one exact fraction per axis.
    den = n * (n - 1) * lsb * lsb
    k = NT_PER_GAUSS * NT_PER_GAUSS
    spread = (
        sqrt_round((n * qx - sx * sx) * k, den),
        sqrt_round((n * qy - sy * sy) * k, den),
        sqrt_round((n * qz - sz * sz) * k, den),
    )
    return n, mean, spread, overflow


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


def mag_record(raw, gain):
    """The FINGERPRINT `mag` block for uncalibrated, body-frame raw counts at gain code `gain`."""
    n, mean, spread, overflow = mag_stats(raw, gain)
    return {
        "n": n,
        "gain": gain,
        "raw": [(int(s[0]), int(s[1]), int(s[2])) for s in raw],
        "mean_nt": mean,
        "spread_nt": spread,
        "overflow": overflow,
        "calibrated": False,
        "world_frame": False,
    }
