"""Register-level models of the HMC5883L (and its QMC5883L/QMC5883P clones) on a fake machine.I2C bus.

Runs on MicroPython and CPython. The simulated hardware layer (hal/sim.py) feeds the model the world's field
at the robot's true pose; tests feed it fixed fields or counts::

    import hmc5883l
    from hal.hmc5883l_model import FakeI2C, HMC5883LModel   # or top-level, with firmware/hal on the path

    bus = FakeI2C()
    chip = bus.attach(HMC5883LModel(field_ut=(20.0, -5.0, -40.0)))   # or source=lambda gain: (x, y, z)
    mag = hmc5883l.HMC5883L(bus, sleep_ms=chip.sleep_ms)              # the driver's waits advance model time
    print(mag.read_raw())

What the HMC5883L model does (datasheet rev. E, "Registers", "Modes of Operation", "Self Test Operation"):

* Registers 0x00 CRA (0x10 at power-up), 0x01 CRB (0x20), 0x02 mode (0x01), 0x03..0x08 data X, Z, Y
  big-endian two's complement, 0x09 status (bit0 RDY, bit1 LOCK), 0x0A..0x0C ID 'H43'. Other addresses read 0,
  writes to read-only registers or undefined bits are ignored.
* One address pointer, set by the register byte of a write; it moves on by one per byte, from 0x08 back to
  0x03 (so repeated 6-byte reads return X, Z, Y again) and from 0x0C or above to 0x00.
* A measurement reads the field source once (the chip's 1..8-sample averaging is the source's business),
  turns counts outside -2048..2047 into OVERFLOW and latches them with RDY set, unless LOCK is set, in which case
  the new data are lost (the chip does that too). LOCK is set by reading some but not all six data bytes, or by
  reading the mode register; reading all six clears LOCK and RDY; writing CRA or the mode register clears LOCK.
* Gain: each measurement uses the gain in effect when the previous one was made, so the first measurement
  after a CRB write still uses the old gain.
* Continuous mode: first measurement 2/f_DO after the mode or CRA write, then one every 1/f_DO. Single mode:
  one measurement 6 ms after the mode write, then the mode register reads 0x03 (idle). 0b10/0b11: idle.
* Bias (CRA MS bits 01/10): the chip subtracts the unbiased from the biased acquisition, so the data are the
  strap field alone: about +1.16 Ga on X and Y, +1.08 Ga on Z times the gain's LSB/Ga (positive), mirrored for
  negative. ``bias_gauss`` changes those values, e.g. to model a chip that fails its self test.

Field source (checked at each measurement, so it may be changed at any time):

* ``source``: a callable ``source(gain_code) -> (x, y, z)`` in counts, X, Y, Z order, already quantised
  (the world simulator's magfuse.sim.magnetic.hmc_counts gives exactly that); values outside the 12-bit range,
  or OVERFLOW, read as OVERFLOW.
* otherwise ``field_ut``: (x, y, z) microtesla, converted at the measurement's gain as
  round(ut / 100 * LSB_per_gauss) (round half to even, as numpy's round in the simulator).

Time: by default the model keeps its own virtual clock in milliseconds, moved on by ``sleep_ms(ms)``: pass
that as the driver's ``sleep_ms`` and a read takes no wall time. ``clock_ms`` adds an external time base: a
callable returning integer milliseconds, e.g. a simulator's clock, or time.ticks_ms (wrap-around handled).
``instant=True`` drops timing altogether: a single measurement completes at the mode write, and in continuous
mode a new measurement lands whenever the bus looks at the chip and the previous one was read. Measurements
land when the bus next addresses the chip (or at sleep_ms); after a gap of many output periods in continuous
mode only the last two call the source, the others are only counted.
"""

import struct

try:
    import errno

    _ENODEV = getattr(errno, "ENODEV", 19)
except ImportError:  # pragma: no cover
    _ENODEV = 19

try:
    from time import ticks_diff as _ticks_diff  # MicroPython: ticks_ms() wraps
except ImportError:  # CPython

    def _ticks_diff(a, b):
        return a - b


# The chip's units have one home, the driver (datasheet Table 9 gains, the overflow code, gauss in uT):
# top-level on the board and the simulated board, magfuse.fw.hmc5883l where CPython loads this file alone.
try:
    from hmc5883l import GAIN_LSB_PER_GAUSS, OVERFLOW, UT_PER_GAUSS
except ImportError:
    from magfuse.fw.hmc5883l import GAIN_LSB_PER_GAUSS, OVERFLOW, UT_PER_GAUSS

HMC5883L_ADDRESS = 0x1E
QMC5883L_ADDRESS = 0x0D
QMC5883P_ADDRESS = 0x2C

ADC_MIN = -2048
ADC_MAX = 2047
# Self-test strap field, gauss (datasheet "Self Test Operation": +452 LSb on X/Y, +421 on Z at gain 5).
SELF_TEST_BIAS_GAUSS = (1.16, 1.16, 1.08)
RATE_HZ = (0.75, 1.5, 3.0, 7.5, 15.0, 30.0, 75.0, 75.0)  # DO code 7 is reserved; run it as the fastest
MEASURE_MS = 6  # single measurement time ("wait 6 ms")

_STATUS_RDY = 0x01
_STATUS_LOCK = 0x02
_MODE_AFTER_SINGLE = 0x03
_ID = b"H43"


def _clip12(count):
    count = int(count)
    return count if ADC_MIN <= count <= ADC_MAX else OVERFLOW


class RegisterDevice:
    """A plain register file of ``size`` bytes behind an 8-bit pointer; the chip models build on it.

    FakeI2C calls begin() at the start of every transaction addressed to the device (the moment to bring
    time-driven state up to date), then read_reg / write_reg per byte and next_reg to move the pointer.
    Models override those; on its own it is a generic device (reads of missing registers give 0).
    """

    address = 0

    def __init__(self, size=256):
        self.pointer = 0
        self.regs = bytearray(size)

    def begin(self):
        """Start of a bus transaction addressed to this device."""

    def read_reg(self, reg):
        """The byte at register reg (reading may have side effects)."""
        return self.regs[reg] if reg < len(self.regs) else 0

    def write_reg(self, reg, value):
        """Store a byte at register reg."""
        if reg < len(self.regs):
            self.regs[reg] = value

    def next_reg(self, reg):
        """Where the pointer goes after an access to reg."""
        return (reg + 1) & 0xFF

    def read_into(self, buf):
        """Read len(buf) bytes from the pointer on (the data phase of an I2C read)."""
        for i in range(len(buf)):
            reg = self.pointer
            buf[i] = self.read_reg(reg) & 0xFF
            self.pointer = self.next_reg(reg)

    def write_from(self, data):
        """Write bytes from the pointer on (the data phase of an I2C write, after the register byte)."""
        for b in data:
            reg = self.pointer
            self.write_reg(reg, b & 0xFF)
            self.pointer = self.next_reg(reg)


class FakeI2C:
    """A stand-in for machine.I2C with chip models attached at 7-bit addresses.

    An address without a device raises OSError(ENODEV), as the ESP32 port does when nothing ACKs.
    ``log=True`` records every transfer in ``self.log`` as (op, addr, register or None, bytes), op 'r' or 'w'.
    """

    def __init__(self, *devices, log=False):
        self.devices = {}
        self.log = [] if log else None
        for dev in devices:
            self.attach(dev)

    def attach(self, device, address=None):
        """Put a device on the bus (at its own ``address`` unless given); returns the device."""
        self.devices[device.address if address is None else address] = device
        return device

    def detach(self, address):
        """Take the device at address off the bus."""
        self.devices.pop(address, None)

    def _dev(self, addr):
        dev = self.devices.get(addr)
        if dev is None:
            raise OSError(_ENODEV, f"no device ACKs at 0x{addr:02X}")
        dev.begin()
        return dev

    @staticmethod
    def _check_addrsize(addrsize):
        if addrsize != 8:
            raise ValueError("the modelled chips use 8-bit register addresses")

    def _record(self, op, addr, reg, data):
        if self.log is not None:
            self.log.append((op, addr, reg, bytes(data)))

    def scan(self):
        """Addresses that ACK, ascending."""
        return sorted(self.devices)

    def readfrom_mem_into(self, addr, memaddr, buf, *, addrsize=8):
        """Set the register pointer to memaddr, then read len(buf) bytes into buf."""
        self._check_addrsize(addrsize)
        dev = self._dev(addr)
        dev.pointer = memaddr & 0xFF
        dev.read_into(buf)
        self._record("r", addr, memaddr, buf)

    def readfrom_mem(self, addr, memaddr, nbytes, *, addrsize=8):
        """Read nbytes from register memaddr on; returns bytes."""
        buf = bytearray(nbytes)
        self.readfrom_mem_into(addr, memaddr, buf, addrsize=addrsize)
        return bytes(buf)

    def writeto_mem(self, addr, memaddr, buf, *, addrsize=8):
        """Write buf to register memaddr on."""
        self._check_addrsize(addrsize)
        dev = self._dev(addr)
        dev.pointer = memaddr & 0xFF
        dev.write_from(buf)
        self._record("w", addr, memaddr, buf)

    def readfrom_into(self, addr, buf, stop=True):
        """Read len(buf) bytes from the device's current pointer."""
        dev = self._dev(addr)
        dev.read_into(buf)
        self._record("r", addr, None, buf)

    def readfrom(self, addr, nbytes, stop=True):
        """Read nbytes from the device's current pointer; returns bytes."""
        buf = bytearray(nbytes)
        self.readfrom_into(addr, buf, stop)
        return bytes(buf)

    def writeto(self, addr, buf, stop=True):
        """Plain write: the first byte sets the pointer, the rest are data. Returns the ACK count."""
        dev = self._dev(addr)
        if len(buf):
            dev.pointer = buf[0] & 0xFF
            dev.write_from(buf[1:])
        self._record("w", addr, None, buf)
        return len(buf)


class HMC5883LModel(RegisterDevice):
    """HMC5883L at 0x1E (see the module docstring for what is modelled).

    source: callable gain_code -> (x, y, z) counts; field_ut: (x, y, z) microtesla, used when source is None.
    bias_gauss: self-test strap field per axis; clock_ms: external millisecond clock; instant: no timing.
    rdy_sticky: RDY is not cleared by reading the data (the datasheet leaves open whether a read clears it in
    continuous mode): a driver that trusts RDY alone then reads one measurement again and again.
    Counters for tests and the simulator: ``measurements`` (how many made), ``last_gain`` (gain code of the
    last one), ``last_counts`` ((x, y, z) of the last one, after clipping); with ``history=True`` the list
    ``history`` gets (gain_code, (x, y, z), latched) for every measurement.
    """

    address = HMC5883L_ADDRESS

    def __init__(
        self,
        source=None,
        field_ut=(0.0, 0.0, 0.0),
        *,
        bias_gauss=SELF_TEST_BIAS_GAUSS,
        clock_ms=None,
        instant=False,
        history=False,
        rdy_sticky=False,
    ):
        super().__init__(0)  # registers kept as named attributes below
        self.history = [] if history else None
        self.rdy_sticky = rdy_sticky
        self.source = source
        self.field_ut = field_ut
        self.bias_gauss = bias_gauss
        self.instant = instant
        self._clock = clock_ms
        self._clock_last = clock_ms() if clock_ms is not None else 0
        self.now_ms = 0.0
        self.cra = 0x10
        self.crb = 0x20
        self.mode = 0x01  # power-up: single-measurement mode, one measurement, then idle
        self.status = 0
        self.data = bytearray(6)
        self._read_mask = 0
        self._gain_active = self.crb >> 5
        self._next_ms = MEASURE_MS
        self.measurements = 0
        self.last_gain = None
        self.last_counts = None
        if instant:
            self._single()

    # --- time ----------------------------------------------------------------------------------------------

    def sleep_ms(self, ms):
        """Move the model's virtual clock on by ms (pass this as the driver's sleep_ms)."""
        self.now_ms += ms
        self.update()

    def _now(self):
        if self._clock is not None:
            t = self._clock()
            self.now_ms += _ticks_diff(t, self._clock_last)
            self._clock_last = t
        return self.now_ms

    def _period_ms(self):
        return 1000.0 / RATE_HZ[(self.cra >> 2) & 7]

    def update(self):
        """Make the measurements that are due by now."""
        now = self._now()
        md = self.mode & 3
        if self.instant:
            if md == 0 and not self.status & (_STATUS_RDY | _STATUS_LOCK):
                self._measure()
            return
        if md == 0:
            # _next_ms is on the model's own clock (now_ms: a running sum of clock differences that never
            # wraps), so plain addition is right here; ticks are only ever differenced in _now.
            period = self._period_ms()
            if now >= self._next_ms:
                late = int((now - self._next_ms) // period)
                if late > 1:
                    # A long gap: count the measurements nobody could see without asking the source for
                    # them (it may be costly); what the registers hold afterwards is the same.
                    self.measurements += late - 1
                    self._gain_active = self.crb >> 5
                    self._next_ms += (late - 1) * period
                while now >= self._next_ms:
                    self._measure()
                    self._next_ms += period
        elif md == 1 and now >= self._next_ms:
            self._single()

    def begin(self):
        self.update()

    def _single(self):
        self._measure()
        self.mode = _MODE_AFTER_SINGLE

    # --- measurement ---------------------------------------------------------------------------------------

    def _measure(self):
        gain = self._gain_active
        self._gain_active = self.crb >> 5  # the gain written to CRB applies from the next measurement on
        ms = self.cra & 3
        if ms == 1 or ms == 2:
            lsb = GAIN_LSB_PER_GAUSS[gain]
            sign = 1 if ms == 1 else -1
            b = self.bias_gauss
            x, y, z = (round(sign * b[0] * lsb), round(sign * b[1] * lsb), round(sign * b[2] * lsb))
        elif self.source is not None:
            x, y, z = self.source(gain)
        else:
            lsb = GAIN_LSB_PER_GAUSS[gain]
            f = self.field_ut
            x, y, z = (
                round(f[0] / UT_PER_GAUSS * lsb),
                round(f[1] / UT_PER_GAUSS * lsb),
                round(f[2] / UT_PER_GAUSS * lsb),
            )
        x, y, z = _clip12(x), _clip12(y), _clip12(z)
        self.measurements += 1
        self.last_gain = gain
        self.last_counts = (x, y, z)
        locked = self.status & _STATUS_LOCK
        if self.history is not None:
            self.history.append((gain, (x, y, z), not locked))
        if locked:
            return  # registers locked: this measurement is not placed
        struct.pack_into(">hhh", self.data, 0, x, z, y)  # register order X, Z, Y
        self.status |= _STATUS_RDY
        self._read_mask = 0

    # --- registers -----------------------------------------------------------------------------------------

    def next_reg(self, reg):
        if reg == 0x08:
            return 0x03
        if reg >= 0x0C:
            return 0x00
        return reg + 1

    def read_reg(self, reg):
        if reg == 0x00:
            return self.cra
        if reg == 0x01:
            return self.crb
        if reg == 0x02:
            self.status |= (
                _STATUS_LOCK  # datasheet, status register: LOCK is set when the mode register is read
            )
            return self.mode
        if 0x03 <= reg <= 0x08:
            self._read_mask |= 1 << (reg - 3)
            value = self.data[reg - 3]
            if self._read_mask == 0x3F:
                self._read_mask = 0
                self.status &= ~(_STATUS_LOCK if self.rdy_sticky else _STATUS_RDY | _STATUS_LOCK) & 0xFF
            else:
                self.status |= _STATUS_LOCK
            return value
        if reg == 0x09:
            return self.status
        if 0x0A <= reg <= 0x0C:
            return _ID[reg - 0x0A]
        return 0

    def write_reg(self, reg, value):
        if reg == 0x00:
            self.cra = value & 0x7F  # CRA7 reserved
            self._unlock()
            self._restart()
        elif reg == 0x01:
            self.crb = value & 0xE0  # CRB4..0 must be 0
        elif reg == 0x02:
            self.mode = value & 0x03
            self._unlock()
            self._restart()

    def _unlock(self):
        self.status &= ~_STATUS_LOCK & 0xFF
        self._read_mask = 0

    def _restart(self):
        md = self.mode & 3
        if md == 0:
            self._next_ms = self.now_ms + 2 * self._period_ms()
        elif md == 1:
            if self.instant:
                self._single()
            else:
                self._next_ms = self.now_ms + MEASURE_MS


class QMC5883LModel(RegisterDevice):
    """Minimal QMC5883L (the usual "GY-271" clone) at 0x0D, so the wrong-chip path can be tested.

    Data X, Y, Z little-endian int16 at 0x00..0x05 (saturating at +-32767 with OVL), status 0x06 (DRDY bit0,
    OVL bit1), temperature 0x07..0x08, CTRL1 0x09 (MODE bits 1..0: 01 continuous; RNG bits 5..4: 2 G = 12000
    LSB/G, 8 G = 3000), CTRL2 0x0A, SET/RESET period 0x0B, chip ID 0x0D = 0xFF. Measurements are instant: in
    continuous mode a new one lands whenever the bus looks and DRDY is clear; reading a data register clears
    DRDY. source(range_code) -> (x, y, z) counts, or field_ut in microtesla.
    """

    address = QMC5883L_ADDRESS
    LSB_PER_GAUSS = (12000, 3000)

    def __init__(self, source=None, field_ut=(0.0, 0.0, 0.0)):
        super().__init__(14)
        self.source = source
        self.field_ut = field_ut
        self.regs[0x0C] = 0x01
        self.regs[0x0D] = 0xFF
        self.measurements = 0

    def begin(self):
        if self.regs[0x09] & 3 == 1 and not self.regs[0x06] & 1:
            self._measure()

    def _measure(self):
        rng = (self.regs[0x09] >> 4) & 1
        if self.source is not None:
            xyz = self.source(rng)
        else:
            lsb = self.LSB_PER_GAUSS[rng]
            xyz = [round(f / UT_PER_GAUSS * lsb) for f in self.field_ut]
        status = 0x01
        out = []
        for c in xyz:
            c = int(c)
            if c > 32767 or c < -32768:
                c = 32767 if c > 0 else -32768
                status |= 0x02
            out.append(c)
        struct.pack_into("<hhh", self.regs, 0, out[0], out[1], out[2])
        self.regs[0x06] = status
        self.measurements += 1

    def next_reg(self, reg):
        return 0 if reg >= 0x0D else reg + 1

    def read_reg(self, reg):
        if reg > 0x0D:
            return 0
        if reg <= 0x05:
            self.regs[0x06] &= 0xFE  # reading data clears DRDY
        return self.regs[reg]

    def write_reg(self, reg, value):
        if 0x09 <= reg <= 0x0B:
            self.regs[reg] = value


class QMC5883PModel(RegisterDevice):
    """The newer QMC5883P at 0x2C, modelled only as far as its chip ID (0x80 at register 0x00)."""

    address = QMC5883P_ADDRESS

    def __init__(self):
        super().__init__(0x10)
        self.regs[0x00] = 0x80

    def write_reg(self, reg, value):
        if 0x0A <= reg <= 0x0B:
            self.regs[reg] = value
