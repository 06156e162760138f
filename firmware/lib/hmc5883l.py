"""HMC5883L three-axis magnetometer over a machine.I2C-like bus (Honeywell HMC5883L datasheet, rev. E).

Runs unchanged on MicroPython and CPython (the host imports it as ``magfuse.fw.hmc5883l``)::

    from machine import I2C
    import hmc5883l

    mag = hmc5883l.HMC5883L(I2C(0, scl=18, sda=19, freq=400_000), gain=1)
    counts = mag.read_raw()            # (x, y, z) counts; an axis reads OVERFLOW (-4096) on overflow
    if not hmc5883l.overflowed(counts):
        print(mag.to_ut(counts))       # microtesla at the current gain
    ok, st = mag.self_test()           # datasheet "Self Test Operation"; configuration is restored

The driver only talks to the bus object (readfrom_mem_into / readfrom_mem / writeto_mem / scan), so
firmware/hal/hmc5883l_model.py drives it in tests. Waits go through ``sleep_ms`` (injectable). The checks of
the chip, its identification when the driver is made and the self test, are hmc5883lcheck's: imported for
each and let go after on MicroPython (a node runs them once or never).

This file is the one home of the chip's units: GAIN_LSB_PER_GAUSS, OVERFLOW, UT_PER_GAUSS and NT_PER_GAUSS
(and counts_to_ut) are imported from here by sampling, the register model, the simulator and the host.
"""

import struct
import sys
import time

try:
    from micropython import const  # pyright: ignore[reportAssignmentType]
except ImportError:  # CPython: the host imports this very file as magfuse.fw.hmc5883l

    def const(x):
        return x


import errno

_ETIMEDOUT = getattr(errno, "ETIMEDOUT", 110)

ADDRESS = const(0x1E)
QMC5883L_ADDRESS = const(0x0D)
QMC5883P_ADDRESS = const(0x2C)

# Configuration register A, DO2..DO0: typical output rate in continuous mode (datasheet Table 5).
RATE_0_75HZ = const(0)
RATE_1_5HZ = const(1)
RATE_3HZ = const(2)
RATE_7_5HZ = const(3)
RATE_15HZ = const(4)
RATE_30HZ = const(5)
RATE_75HZ = const(6)
RATE_HZ = (0.75, 1.5, 3.0, 7.5, 15.0, 30.0, 75.0)

# Configuration register A, MS1..MS0: measurement configuration (datasheet Table 6).
BIAS_NONE = const(0)
BIAS_POSITIVE = const(1)
BIAS_NEGATIVE = const(2)

# Mode register, MD1..MD0 (datasheet Table 12). The chip also reports 0b11 as idle.
MODE_CONTINUOUS = const(0)
MODE_SINGLE = const(1)
MODE_IDLE = const(2)

# Configuration register B, GN2..GN0 -> LSB per gauss (datasheet Table 9).
GAIN_LSB_PER_GAUSS = (1370, 1090, 820, 660, 440, 390, 330, 230)
AVERAGING = (1, 2, 4, 8)  # MA1..MA0 = 00, 01, 10, 11
# A data register's value on ADC over/underflow or bias math overflow (datasheet, "Data Output X Registers").
OVERFLOW = const(-4096)
UT_PER_GAUSS = 100.0  # 1 gauss = 100 uT
NT_PER_GAUSS = const(100000)  # = 100000 nT (an int: sampling's arithmetic is integer only)

_REG_CRA = const(0x00)
_REG_CRB = const(0x01)
_REG_MODE = const(0x02)
_REG_DATA = const(0x03)  # X MSB; six bytes X, Z, Y, each big-endian two's complement
_REG_STATUS = const(0x09)
_STATUS_RDY = const(0x01)
_STATUS_LOCK = const(0x02)
MEASURE_MS = const(6)  # "wait 6 ms" after a mode write before data is ready
_NAN = float("nan")
# Output period per rate code, ms, rounded up.
_PERIOD_MS = (1334, 667, 334, 134, 67, 34, 14)


def _cpython_sleep_ms(ms):
    time.sleep(ms / 1000)


_sleep_ms = getattr(time, "sleep_ms", _cpython_sleep_ms)


def _plain_diff(a, b):
    return a - b


_ticks_diff = getattr(time, "ticks_diff", _plain_diff)


def overflowed(counts):
    """True if any axis of a raw reading is the overflow marker OVERFLOW."""
    return counts[0] == OVERFLOW or counts[1] == OVERFLOW or counts[2] == OVERFLOW


def counts_to_ut(count, gain):
    """One axis' count to microtesla at gain code 0..7; OVERFLOW gives NaN."""
    if count == OVERFLOW:
        return _NAN
    return count / GAIN_LSB_PER_GAUSS[gain] * UT_PER_GAUSS


class HMC5883L:
    """Driver for one HMC5883L; ``i2c`` is a ready machine.I2C/SoftI2C (or a fake with the same methods).

    gain: code 0..7 (GAIN_LSB_PER_GAUSS); averaging: 1/2/4/8; rate: RATE_* code; mode: MODE_*.
    sleep_ms: the wait function (default time.sleep_ms); poll_ms: status poll interval; timeout_ms: how long
    read_raw() waits for data (default: three output periods at the current rate).

    In continuous mode a reading counts as new only when RDY is set *and* one data-output period has passed
    since the last read: whether RDY clears on a data read is not settled by the datasheet, and a chip whose
    RDY stays set would otherwise give the same measurement again. The period is timed on clock_ms (with
    ticks_diff; the board's ticks on a node); without one, on the driver's own waits, the only time it knows.
    """

    def __init__(
        self,
        i2c,
        address=ADDRESS,
        *,
        gain=1,
        averaging=8,
        rate=RATE_15HZ,
        mode=MODE_CONTINUOUS,
        sleep_ms=None,
        poll_ms=5,
        timeout_ms=None,
        clock_ms=None,
        ticks_diff=None,
    ):
        self._i2c = i2c
        self._clock = clock_ms
        if ticks_diff is None:
            ticks_diff = _ticks_diff if clock_ms is not None else _plain_diff
        self._diff = ticks_diff
        self._slept = 0  # ms the driver itself has waited: the clock when none is given
        self._last_read = None  # clock at the last data read (continuous mode), or None
        self._addr = address
        self._sleep_fn = sleep_ms if sleep_ms is not None else _sleep_ms
        self._poll_ms = poll_ms
        self._timeout_ms = timeout_ms
        # Scratch buffers, allocated once: the read path then allocates nothing but its result tuple.
        self._data = bytearray(6)
        self._status = bytearray(1)
        self._wbuf = bytearray(1)
        self._cra = 0
        self._mode = MODE_IDLE
        self._discard = 0
        self.gain = 1
        self.lsb_per_gauss = GAIN_LSB_PER_GAUSS[1]
        self._check_id()
        self.configure(averaging=averaging, rate=rate, bias=BIAS_NONE)
        self.set_gain(gain)
        self.set_mode(mode)

    def _sleep(self, ms):
        self._slept += ms
        self._sleep_fn(ms)

    def _now(self):
        return self._clock() if self._clock is not None else self._slept

    # --- identification -------------------------------------------------------------------------------------

    def _check_id(self):
        _checks("check_id", self)

    # --- configuration --------------------------------------------------------------------------------------

    def _write(self, reg, value):
        self._wbuf[0] = value
        self._i2c.writeto_mem(self._addr, reg, self._wbuf)

    def configure(self, *, averaging=None, rate=None, bias=None):
        """Write configuration register A; arguments left None keep their current value."""
        cra = self._cra
        if averaging is not None:
            if averaging not in AVERAGING:
                raise ValueError("averaging must be 1, 2, 4 or 8")
            cra = (cra & 0x1F) | (AVERAGING.index(averaging) << 5)
        if rate is not None:
            if not 0 <= rate <= RATE_75HZ:
                raise ValueError("rate code must be 0..6 (7 is reserved)")
            cra = (cra & 0x63) | (rate << 2)
        if bias is not None:
            if not 0 <= bias <= BIAS_NEGATIVE:
                raise ValueError("bias must be BIAS_NONE, BIAS_POSITIVE or BIAS_NEGATIVE")
            cra = (cra & 0x7C) | bias
        self._cra = cra
        self._write(_REG_CRA, cra)

    @property
    def averaging(self):
        """Samples averaged per output (1, 2, 4 or 8)."""
        return AVERAGING[(self._cra >> 5) & 3]

    @property
    def rate(self):
        """Output rate code (RATE_*)."""
        return (self._cra >> 2) & 7

    @property
    def bias(self):
        """Measurement configuration (BIAS_*)."""
        return self._cra & 3

    @property
    def mode(self):
        """Operating mode (MODE_*)."""
        return self._mode

    def set_gain(self, gain):
        """Set the gain code 0..7 (configuration register B); the next fresh reading is dropped."""
        if not 0 <= gain <= 7:
            raise ValueError("gain code must be 0..7")
        self._write(_REG_CRB, gain << 5)
        self.gain = gain
        self.lsb_per_gauss = GAIN_LSB_PER_GAUSS[gain]
        # Datasheet: the first measurement after a gain change still uses the old gain. Flush whatever is
        # latched now (made before the change), then drop the next measurement too.
        self._i2c.readfrom_mem_into(self._addr, _REG_DATA, self._data)
        self._discard = 1

    def set_mode(self, mode):
        """Continuous, single (each read_raw() starts one measurement) or idle."""
        if mode == MODE_SINGLE:
            # The chip goes idle after every single measurement anyway; read_raw() starts each one.
            self._write(_REG_MODE, MODE_IDLE)
        elif mode == MODE_CONTINUOUS or mode == MODE_IDLE:
            self._write(_REG_MODE, mode)
        else:
            raise ValueError("mode must be MODE_CONTINUOUS, MODE_SINGLE or MODE_IDLE")
        self._mode = mode

    # --- reading --------------------------------------------------------------------------------------------

    def status(self):
        """The status register: bit 0 RDY (new data), bit 1 LOCK (data registers partly read)."""
        self._i2c.readfrom_mem_into(self._addr, _REG_STATUS, self._status)
        return self._status[0]

    def ready(self):
        """True when a new measurement is in the data registers: RDY, and in continuous mode one output
        period since the last read (a chip whose RDY never clears still gives distinct readings)."""
        if not self._period_passed():
            return False
        return bool(self.status() & _STATUS_RDY)

    def _period_passed(self):
        last = self._last_read
        if last is None or self._mode != MODE_CONTINUOUS:
            return True
        return self._diff(self._now(), last) >= _PERIOD_MS[self.rate]

    def wait_ready(self):
        """Poll RDY until set; OSError(ETIMEDOUT) after timeout_ms."""
        limit = self._timeout_ms
        if limit is None:
            limit = 3 * _PERIOD_MS[self.rate] + 2 * MEASURE_MS
        waited = 0
        while not (self._period_passed() and self.status() & _STATUS_RDY):
            if waited >= limit:
                raise OSError(_ETIMEDOUT, f"HMC5883L at 0x{self._addr:02X}: no data ready after {waited} ms")
            self._sleep(self._poll_ms)
            waited += self._poll_ms

    def read_raw(self):
        """One measurement as (x, y, z) counts in X, Y, Z order; an overflowed axis reads OVERFLOW."""
        if self._mode == MODE_IDLE:
            raise RuntimeError("HMC5883L is idle: set_mode(MODE_CONTINUOUS) or set_mode(MODE_SINGLE) first")
        buf = self._data
        while True:
            if self._mode == MODE_SINGLE:
                self._write(_REG_MODE, MODE_SINGLE)
                self._sleep(MEASURE_MS)
            self.wait_ready()
            # All six bytes in one transfer: a partial read sets LOCK and blocks new data.
            self._i2c.readfrom_mem_into(self._addr, _REG_DATA, buf)
            self._last_read = self._now()
            if self._discard:
                self._discard -= 1
                continue
            x, z, y = struct.unpack_from(">hhh", buf)  # registers come X, Z, Y
            return x, y, z

    def to_ut(self, counts):
        """Counts (x, y, z) to microtesla at the current gain; overflowed axes give NaN."""
        g = self.gain
        return counts_to_ut(counts[0], g), counts_to_ut(counts[1], g), counts_to_ut(counts[2], g)

    def to_nt(self, counts):
        """Counts (x, y, z) to nanotesla at the current gain; overflowed axes give NaN."""
        lsb = self.lsb_per_gauss
        return tuple(_NAN if c == OVERFLOW else c * NT_PER_GAUSS / lsb for c in counts)

    def read_ut(self):
        """One measurement in microtesla (NaN on an overflowed axis)."""
        return self.to_ut(self.read_raw())

    # --- self test ------------------------------------------------------------------------------------------

    def self_test(self, negative=False):
        """Datasheet self test at gain 5; returns (passed, (x, y, z) counts). Configuration is restored.

        Positive bias must read 243..575 on every axis (about +452 X/Y, +421 Z); negative bias the mirror
        (hmc5883lcheck.self_test).
        """
        return _checks("self_test", self, negative)


def _checks(name, *args):
    """hmc5883lcheck.<name>(*args): the module imported for the call and, on MicroPython, let go after."""
    try:  # the host imports this file as magfuse.fw.hmc5883l, MicroPython as the top-level hmc5883l
        from . import hmc5883lcheck
    except ImportError:
        import hmc5883lcheck
    try:
        return getattr(hmc5883lcheck, name)(*args)
    finally:
        if sys.implementation.name == "micropython":
            sys.modules.pop("hmc5883lcheck", None)
