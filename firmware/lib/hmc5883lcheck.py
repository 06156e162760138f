"""The HMC5883L driver's checks of the chip: its identification when the driver is made, and the datasheet's
self test. hmc5883l.HMC5883L imports this module for each and, on MicroPython, lets it go after: a node
runs them once at boot or never, and their code and texts (about 1 KB on the 32-bit port) would otherwise
hold heap a model needs.

    hmc5883lcheck.check_id(mag)         # OSError(ENODEV, one sentence naming a clone or the bus scan)
    hmc5883lcheck.self_test(mag)        # what mag.self_test() returns: (passed, (x, y, z) counts)
"""

import errno

try:  # the host imports this file as magfuse.fw.hmc5883lcheck, MicroPython as the top-level one
    from micropython import const  # pyright: ignore[reportAssignmentType]
except ImportError:

    def const(x):
        return x


try:
    from . import hmc5883l
except ImportError:
    import hmc5883l

_ENODEV = getattr(errno, "ENODEV", 19)

# Self test (datasheet "Self Test Operation"): gain 5, limits for that gain only.
SELF_TEST_GAIN = const(5)
SELF_TEST_MIN = const(243)
SELF_TEST_MAX = const(575)

_REG_ID = const(0x0A)  # 'H', '4', '3' at 0x0A..0x0C


def check_id(mag):
    """OSError(ENODEV) unless the chip at mag's address reads the HMC5883L's ID."""
    ident = bytearray(3)
    try:
        mag._i2c.readfrom_mem_into(mag._addr, _REG_ID, ident)
    except OSError:
        raise OSError(_ENODEV, _absent_message(mag)) from None
    if ident != b"H43":
        raise OSError(
            _ENODEV,
            f"HMC5883L: the device at 0x{mag._addr:02X} has ID {_hex(ident)}, expected "
            "48 34 33 ('H43'); a clone such as the QMC5883L 'version A' / DA5883?",
        )


def _absent_message(mag):
    # Most "GY-271 HMC5883L" boards carry a QMC5883L (or the newer QMC5883P): name it, it is the usual cause.
    try:
        found = mag._i2c.scan()
    except OSError:
        found = []
    where = f"HMC5883L: nothing answers at 0x{mag._addr:02X}; "
    if hmc5883l.QMC5883L_ADDRESS in found:
        return where + (
            "found a QMC5883L clone at 0x0D, not an HMC5883L; it needs a QMC5883L driver "
            "(data X, Y, Z little-endian at 0x00, ID register 0x0D reads 0xFF)"
        )
    if hmc5883l.QMC5883P_ADDRESS in found:
        return where + (
            "found a QMC5883P clone at 0x2C, not an HMC5883L; it needs a QMC5883P driver "
            "(chip ID 0x80 at register 0x00)"
        )
    seen = ", ".join(f"0x{a:02X}" for a in found) if found else "no devices"
    return where + f"check SDA/SCL wiring, 3.3 V supply and pull-ups (bus scan: {seen})"


def _hex(data):
    return " ".join(f"{b:02X}" for b in data)


def self_test(mag, negative=False):
    """Datasheet self test at gain 5: (passed, (x, y, z) counts); mag's configuration is restored.

    Positive bias must read 243..575 on every axis (about +452 X/Y, +421 Z); negative bias the mirror.
    """
    drv = hmc5883l
    cra, gain, mode = mag._cra, mag.gain, mag.mode
    try:
        # 8-average, 15 Hz, the bias (datasheet self-test step 1). The driver's shadow of the register
        # follows the chip, so waits are timed for the self test's 15 Hz, not the user's rate.
        mag.configure(
            averaging=8, rate=drv.RATE_15HZ, bias=drv.BIAS_NEGATIVE if negative else drv.BIAS_POSITIVE
        )
        mag.set_gain(SELF_TEST_GAIN)  # also arranges to drop the first (old-gain) reading
        mag.set_mode(drv.MODE_CONTINUOUS)
        mag._sleep(drv.MEASURE_MS)
        counts = mag.read_raw()
    finally:
        mag._cra = cra
        mag.configure()  # register A as it was
        mag.set_gain(gain)
        mag.set_mode(mode)
    lo, hi = (-SELF_TEST_MAX, -SELF_TEST_MIN) if negative else (SELF_TEST_MIN, SELF_TEST_MAX)
    passed = lo <= counts[0] <= hi and lo <= counts[1] <= hi and lo <= counts[2] <= hi
    return passed, counts
