"""HMC5883L driver checks against the register model, shared by CPython and the MicroPython unix port.

Every check takes the driver module and the model module, so tests/test_hmc5883l.py runs the very same
functions under CPython (magfuse.fw.hmc5883l) and runs this file as a script under `micropython`
(MICROPYPATH=firmware/lib:firmware/hal), where it prints "ok <name>" per check and exits 1 on any failure.
Golden numbers: datasheet Table 9 (gain -> LSB/Ga and mG/LSb) and "Self Test Operation" (+452/+421 LSb at
gain 5, limits 243..575).
"""

import math
import struct
import sys

# Datasheet Table 9: gain code -> LSB per gauss, and the digital resolution column in mG per LSB.
GOLDEN_LSB = (1370, 1090, 820, 660, 440, 390, 330, 230)
GOLDEN_MG_PER_LSB = (0.73, 0.92, 1.22, 1.52, 2.27, 2.56, 3.03, 4.35)
FIELD_UT = (50.0, -30.0, 20.0)  # 0.5, -0.3, 0.2 Ga: exact counts at every gain, no rounding ties
GOLDEN_COUNTS = (
    (685, -411, 274),
    (545, -327, 218),
    (410, -246, 164),
    (330, -198, 132),
    (220, -132, 88),
    (195, -117, 78),
    (165, -99, 66),
    (115, -69, 46),
)


def _setup(drv, mdl, **kw):
    model_kw = {}
    for key in ("source", "field_ut", "bias_gauss", "history"):
        if key in kw:
            model_kw[key] = kw.pop(key)
    bus = mdl.FakeI2C(log=kw.pop("log", False))
    chip = bus.attach(mdl.HMC5883LModel(**model_kw))
    mag = drv.HMC5883L(bus, sleep_ms=chip.sleep_ms, **kw)
    return bus, chip, mag


def _error(fn, *args, **kw):
    try:
        fn(*args, **kw)
    except OSError as e:
        return e
    raise AssertionError("no OSError raised")


def _counter():
    state = [0]

    def source(gain):
        state[0] += 1
        return state[0], -state[0], 2 * state[0]

    return source


def check_id(drv, mdl):
    bus, chip, mag = _setup(drv, mdl)
    assert bus.readfrom_mem(0x1E, 0x0A, 3) == b"H43"
    # Typical init per datasheet: CRA 0x70 (8-average, 15 Hz, normal), CRB gain << 5, mode 0 (continuous).
    assert (chip.cra, chip.crb, chip.mode) == (0x70, 0x20, 0x00), (chip.cra, chip.crb, chip.mode)
    assert (mag.averaging, mag.rate, mag.bias, mag.mode) == (
        8,
        drv.RATE_15HZ,
        drv.BIAS_NONE,
        drv.MODE_CONTINUOUS,
    )
    # Something at 0x1E with another ID (e.g. the QMC5883L "version A" clone): named, with its ID bytes.
    bus2 = mdl.FakeI2C()
    bus2.attach(mdl.QMC5883LModel(), address=0x1E)
    e = _error(drv.HMC5883L, bus2, sleep_ms=chip.sleep_ms)
    msg = str(e)
    assert "0x1E" in msg and "H43" in msg and "00 00 01" in msg, msg


def check_nothing_on_bus(drv, mdl):
    e = _error(drv.HMC5883L, mdl.FakeI2C())
    msg = str(e)
    assert e.args[0] == 19, e.args  # ENODEV
    assert "0x1E" in msg and "nothing answers" in msg and "no devices" in msg, msg
    bus = mdl.FakeI2C()
    bus.attach(mdl.RegisterDevice(), address=0x68)  # some other chip: listed, not mistaken for a clone
    msg = str(_error(drv.HMC5883L, bus))
    assert "0x1E" in msg and "0x68" in msg and "QMC" not in msg, msg


def check_wrong_chip(drv, mdl):
    bus = mdl.FakeI2C(mdl.QMC5883LModel())
    msg = str(_error(drv.HMC5883L, bus))
    assert "found a QMC5883L clone at 0x0D, not an HMC5883L" in msg, msg
    assert "0x1E" in msg, msg
    bus = mdl.FakeI2C(mdl.QMC5883PModel())
    msg = str(_error(drv.HMC5883L, bus))
    assert "QMC5883P" in msg and "0x2C" in msg and "not an HMC5883L" in msg, msg


def check_gain_scale(drv, mdl):
    assert tuple(drv.GAIN_LSB_PER_GAUSS) == GOLDEN_LSB
    assert tuple(mdl.GAIN_LSB_PER_GAUSS) == GOLDEN_LSB
    for g in range(8):
        assert round(1000 / drv.GAIN_LSB_PER_GAUSS[g], 2) == GOLDEN_MG_PER_LSB[g], g
    bus, chip, mag = _setup(drv, mdl, field_ut=FIELD_UT)
    for g in range(8):
        mag.set_gain(g)
        assert chip.crb == g << 5 and mag.lsb_per_gauss == GOLDEN_LSB[g]
        raw = mag.read_raw()
        assert raw == GOLDEN_COUNTS[g], (g, raw)
        assert chip.last_gain == g
        ut = mag.to_ut(raw)
        for axis in range(3):
            assert abs(ut[axis] - FIELD_UT[axis]) < 1e-9, (g, ut)
    mag.set_gain(1)
    assert mag.to_nt((1090, -545, 0)) == (100000.0, -50000.0, 0.0)
    assert mag.to_ut((1090, -545, 0)) == (100.0, -50.0, 0.0)
    assert drv.counts_to_ut(390, 5) == 100.0
    for bad in (-1, 8):
        try:
            mag.set_gain(bad)
        except ValueError:
            continue
        raise AssertionError(f"gain {bad} accepted")


def check_axis_order(drv, mdl):
    bus, chip, mag = _setup(drv, mdl, source=lambda gain: (100, -200, 300), log=True)
    mag.read_raw()  # the first read after init drops the measurement made at the power-up gain
    bus.log.clear()
    assert mag.read_raw() == (100, -200, 300)
    # The registers hold X, Z, Y big-endian; the driver read them in one 6-byte transfer from 0x03.
    assert struct.unpack(">hhh", bytes(chip.data)) == (100, 300, -200)
    assert bytes(chip.data) == b"\x00\x64\x01\x2c\xff\x38"
    data_reads = [entry for entry in bus.log if entry[0] == "r" and entry[2] == 0x03]
    assert len(data_reads) == 1 and len(data_reads[0][3]) == 6, bus.log
    assert all(entry[2] in (0x03, 0x09) for entry in bus.log if entry[0] == "r"), bus.log


def check_overflow(drv, mdl):
    values = [(3000, 5, -2049)]
    bus, chip, mag = _setup(drv, mdl, source=lambda gain: values[0])
    raw = mag.read_raw()
    assert raw == (-4096, 5, -4096), raw
    assert bytes(chip.data)[0:2] == b"\xf0\x00"  # -4096 on the wire
    assert drv.overflowed(raw)
    ut = mag.to_ut(raw)
    assert math.isnan(ut[0]) and math.isnan(ut[2]) and not math.isnan(ut[1]), ut
    nt = mag.to_nt(raw)
    assert math.isnan(nt[0]) and abs(nt[1] - 5 * 100000 / 1090) < 1e-6, nt
    values[0] = (2047, -2048, -4096)  # the range limits are valid; -4096 from the simulator passes through
    raw = mag.read_raw()
    assert raw == (2047, -2048, -4096), raw
    assert drv.overflowed(raw) and not drv.overflowed((2047, -2048, 0))
    # Overflow clears at the next valid measurement.
    values[0] = (1, 2, 3)
    assert mag.read_raw() == (1, 2, 3)


def check_self_test_pass(drv, mdl):
    bus, chip, mag = _setup(drv, mdl, field_ut=FIELD_UT, history=True)
    before = len(chip.history)
    ok, counts = mag.self_test()
    assert ok and counts == (452, 452, 421), (ok, counts)  # 1.16 and 1.08 Ga at 390 LSb/Ga
    # The first measurement after the gain change was made at the old gain (1090: 1264) and dropped.
    during = chip.history[before:]
    assert (1, (1264, 1264, 1177), True) in during, during
    # Configuration restored, and the next reading is at the old gain again (the gain-5 one is dropped).
    assert (chip.cra, chip.crb, chip.mode) == (0x70, 0x20, 0x00), (chip.cra, chip.crb, chip.mode)
    assert mag.gain == 1 and mag.read_raw() == GOLDEN_COUNTS[1]
    ok, counts = mag.self_test(negative=True)
    assert ok and counts == (-452, -452, -421), (ok, counts)
    assert (chip.cra, chip.crb, chip.mode) == (0x70, 0x20, 0x00)
    # A driver left in single mode at 75 Hz, 1 sample, comes back so (chip idle between measurements); the
    # self test's own 15 Hz sets its waits, not the driver's rate.
    bus, chip, mag = _setup(
        drv, mdl, field_ut=FIELD_UT, mode=drv.MODE_SINGLE, gain=3, rate=drv.RATE_75HZ, averaging=1
    )
    ok, counts = mag.self_test()
    assert ok and mag.mode == drv.MODE_SINGLE and chip.mode == 0x02 and chip.crb == 3 << 5
    assert chip.cra == 0x18 and (mag.rate, mag.averaging, mag.bias) == (drv.RATE_75HZ, 1, drv.BIAS_NONE)
    assert mag.read_raw() == GOLDEN_COUNTS[3]


def check_self_test_fail(drv, mdl):
    for bias, expect in (((0.3, 1.16, 1.08), (117, 452, 421)), ((1.16, 1.16, 2.0), (452, 452, 780))):
        bus, chip, mag = _setup(drv, mdl, bias_gauss=bias)
        ok, counts = mag.self_test()
        assert not ok and counts == expect, (bias, ok, counts)
        ok, counts = mag.self_test(negative=True)
        assert not ok, (bias, counts)
    # A bias that overflows the ADC at gain 5 (> 2047 counts) reads -4096 and fails.
    bus, chip, mag = _setup(drv, mdl, bias_gauss=(6.0, 1.16, 1.08))
    ok, counts = mag.self_test()
    assert not ok and counts[0] == -4096, counts


def check_single_vs_continuous(drv, mdl):
    # Continuous: the chip measures at 15 Hz on its own; successive reads give fresh, distinct measurements.
    bus, chip, mag = _setup(drv, mdl, source=_counter())
    a, b, c = mag.read_raw(), mag.read_raw(), mag.read_raw()
    assert a[0] < b[0] < c[0] and b == (b[0], -b[0], 2 * b[0]), (a, b, c)
    assert chip.mode == 0x00 and not chip.status & 0x01  # RDY cleared by reading all six bytes
    n = chip.measurements
    chip.sleep_ms(1000)
    assert 14 <= chip.measurements - n <= 16, chip.measurements - n
    # Single: nothing happens until read_raw() starts a measurement; then the chip goes idle again.
    bus, chip, mag = _setup(drv, mdl, source=_counter(), mode=drv.MODE_SINGLE)
    assert chip.mode & 0x02, chip.mode  # idle
    first = mag.read_raw()  # the first one after init's gain write was dropped: measurement no. 2
    n = chip.measurements
    chip.sleep_ms(1000)
    assert chip.measurements == n
    second = mag.read_raw()
    assert chip.measurements == n + 1 and second[0] == first[0] + 1, (first, second)
    assert chip.mode == 0x03, chip.mode  # idle again after the single measurement
    # Idle: read_raw() refuses rather than waiting for data that never comes.
    mag.set_mode(drv.MODE_IDLE)
    try:
        mag.read_raw()
    except RuntimeError:
        pass
    else:
        raise AssertionError("read_raw in idle mode")
    # Chip stopped behind the driver's back: a timeout naming the address, not a hang.
    mag.set_mode(drv.MODE_CONTINUOUS)
    mag.read_raw()
    bus.writeto_mem(0x1E, 0x02, b"\x02")
    e = _error(mag.read_raw)
    assert e.args[0] == 110 and "0x1E" in str(e), e.args


def check_gain_change_discard(drv, mdl):
    def source(gain):
        return gain * 100 + 1, gain * 100 + 2, gain * 100 + 3

    bus, chip, mag = _setup(drv, mdl, source=source, history=True)
    assert mag.read_raw() == (101, 102, 103)
    chip.sleep_ms(100)  # an unread old-gain measurement waits in the registers (RDY) at the gain change
    assert chip.status & 0x01
    before = len(chip.history)
    mag.set_gain(4)
    assert mag.read_raw() == (401, 402, 403)
    made = chip.history[before:]
    assert made[0][0] == 1 and made[-1][0] == 4, made  # old gain first, dropped by the driver
    # The model on its own, without the driver: the first single measurement after the CRB write is old-gain.
    bus.writeto_mem(0x1E, 0x02, b"\x02")
    bus.writeto_mem(0x1E, 0x01, bytes([2 << 5]))
    for expect in ((401, 403, 402), (201, 203, 202)):  # register order X, Z, Y
        bus.writeto_mem(0x1E, 0x02, b"\x01")
        chip.sleep_ms(6)
        assert bus.readfrom_mem(0x1E, 0x09, 1) == b"\x01"
        assert struct.unpack(">hhh", bus.readfrom_mem(0x1E, 0x03, 6)) == expect


def check_model_registers(drv, mdl):
    bus = mdl.FakeI2C()
    chip = bus.attach(mdl.HMC5883LModel(source=lambda g: (1, 2, 3)))
    assert bus.scan() == [0x1E]
    assert bus.readfrom_mem(0x1E, 0x00, 3) == b"\x10\x20\x01"  # power-up CRA, CRB, mode
    bus.writeto_mem(0x1E, 0x00, b"\x70\xa0\x00")  # auto-increment over CRA, CRB, mode
    assert (chip.cra, chip.crb, chip.mode) == (0x70, 0xA0, 0x00)
    assert bus.writeto(0x1E, b"\x0a") == 1  # pointer only
    assert bus.readfrom(0x1E, 4) == b"H43\x70"  # 0x0C wraps to 0x00
    bus.writeto_mem(0x1E, 0x0A, b"zz")  # read-only: ignored
    assert bus.readfrom_mem(0x1E, 0x0A, 3) == b"H43"
    chip.sleep_ms(200)
    assert bus.readfrom_mem(0x1E, 0x09, 1)[0] & 0x01  # RDY
    burst = bus.readfrom_mem(0x1E, 0x03, 12)  # 0x08 wraps back to 0x03
    assert burst[:6] == burst[6:] == b"\x00\x01\x00\x03\x00\x02", burst
    assert bus.readfrom_mem(0x1E, 0x09, 1) == b"\x00"  # all six read: RDY and LOCK clear
    chip.sleep_ms(70)
    bus.readfrom_mem(0x1E, 0x03, 2)  # partial read: LOCK, and no new data while locked
    assert bus.readfrom_mem(0x1E, 0x09, 1) == b"\x03"
    n = chip.measurements
    chip.sleep_ms(70)
    assert chip.measurements == n + 1 and bus.readfrom_mem(0x1E, 0x09, 1) == b"\x03"
    bus.readfrom_mem(0x1E, 0x05, 4)  # the rest of the six: unlocked
    assert bus.readfrom_mem(0x1E, 0x09, 1) == b"\x00"
    e = _error(bus.readfrom_mem, 0x1F, 0x00, 1)
    assert e.args[0] == 19
    assert _error(bus.writeto_mem, 0x0D, 0x09, b"\x01").args[0] == 19
    try:
        bus.readfrom_mem(0x1E, 0x00, 1, addrsize=16)
    except ValueError:
        pass
    else:
        raise AssertionError("addrsize 16 accepted")
    # field_ut is converted at the measurement's gain (1090 LSB/Ga after the CRB write has taken effect).
    chip.source = None
    chip.field_ut = (10.0, -2.0, 100.0)
    bus.writeto_mem(0x1E, 0x01, b"\x20")
    chip.sleep_ms(200)
    x, z, y = struct.unpack(">hhh", bus.readfrom_mem(0x1E, 0x03, 6))
    assert (x, y, z) == (109, -22, 1090), (x, y, z)


def check_timing_options(drv, mdl):
    # instant: no timing at all, the driver's waits can be no-ops.
    bus = mdl.FakeI2C()
    chip = bus.attach(mdl.HMC5883LModel(source=_counter(), instant=True))
    mag = drv.HMC5883L(bus, sleep_ms=lambda ms: None)
    a, b = mag.read_raw(), mag.read_raw()
    assert b[0] == a[0] + 1, (a, b)
    assert mag.self_test() == (True, (452, 452, 421))
    mag.set_mode(drv.MODE_SINGLE)
    c = mag.read_raw()
    assert c[0] > b[0] and chip.mode == 0x03
    # An external clock (a simulator's, or time.ticks_ms) drives the model; here the driver advances it.
    t = [1000]

    def advance(ms):
        t[0] += ms

    bus = mdl.FakeI2C()
    chip = bus.attach(mdl.HMC5883LModel(field_ut=FIELD_UT, clock_ms=lambda: t[0]))
    mag = drv.HMC5883L(bus, sleep_ms=advance, rate=drv.RATE_75HZ)
    start = t[0]
    assert mag.read_raw() == GOLDEN_COUNTS[1]
    assert 2 * 1000 / 75 <= t[0] - start <= 60, t[0] - start  # 2/f_DO to the first, then the dropped one


def check_qmc_model(drv, mdl):
    bus = mdl.FakeI2C()
    qmc = bus.attach(mdl.QMC5883LModel(field_ut=(20.0, -10.0, 5.0)))
    assert bus.readfrom_mem(0x0D, 0x0D, 1) == b"\xff" and qmc.measurements == 0  # ID; standby at power-up
    bus.writeto_mem(0x0D, 0x09, b"\x01")  # continuous, 10 Hz, 2 G (12000 LSB/G), OSR 512
    assert bus.readfrom_mem(0x0D, 0x06, 1) == b"\x01"  # DRDY
    assert struct.unpack("<hhh", bus.readfrom_mem(0x0D, 0x00, 6)) == (2400, -1200, 600)  # X, Y, Z LE
    bus.writeto_mem(0x0D, 0x09, b"\x11")  # 8 G: 3000 LSB/G (a measurement landed as the write began)
    bus.readfrom_mem(0x0D, 0x00, 6)
    assert struct.unpack("<hhh", bus.readfrom_mem(0x0D, 0x00, 6)) == (600, -300, 150)
    qmc.field_ut = (300.0, 0.0, 0.0)
    bus.writeto_mem(0x0D, 0x09, b"\x01")
    bus.readfrom_mem(0x0D, 0x00, 6)
    assert bus.readfrom_mem(0x0D, 0x06, 1) == b"\x03"  # DRDY + OVL: 36000 counts saturate
    assert struct.unpack("<hhh", bus.readfrom_mem(0x0D, 0x00, 6))[0] == 32767
    bus.attach(mdl.QMC5883PModel())
    assert bus.scan() == [0x0D, 0x2C] and bus.readfrom_mem(0x2C, 0x00, 1) == b"\x80"


CHECKS = (
    check_id,
    check_nothing_on_bus,
    check_wrong_chip,
    check_gain_scale,
    check_axis_order,
    check_overflow,
    check_self_test_pass,
    check_self_test_fail,
    check_single_vs_continuous,
    check_gain_change_discard,
    check_model_registers,
    check_timing_options,
    check_qmc_model,
)


def main(drv, mdl):
    """Run every check; print one line each and a summary; return the number that failed."""
    print("driver", drv.__file__)
    print("model", mdl.__file__)
    failed = 0
    for check in CHECKS:
        try:
            check(drv, mdl)
        except Exception as e:  # report every check, not only the first failure
            failed += 1
            print("FAIL", check.__name__, repr(e))
            show = getattr(sys, "print_exception", None)
            if show is not None:
                show(e)
        else:
            print("ok", check.__name__)
    print(f"{len(CHECKS) - failed} passed, {failed} failed")
    return failed


if __name__ == "__main__":
    import hmc5883l
    import hmc5883l_model

    sys.exit(1 if main(hmc5883l, hmc5883l_model) else 0)
