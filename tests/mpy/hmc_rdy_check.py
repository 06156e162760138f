"""A sensor whose RDY bit never clears (firmware/hal/hmc5883l_model.py, rdy_sticky=True): the driver's
output-period gate still gives one distinct measurement per read. Shared by CPython
(tests/test_node_faults.py) and the MicroPython unix port (run as a script, MICROPYPATH=firmware/lib:
firmware/hal), where it prints "ok" and exits 1 on a failure.
"""

import sys


def check(drv, mdl, sticky=True):
    """10 reads in continuous mode at 75 Hz from a chip whose every measurement differs: the readings
    are 10 distinct measurements, each read once. Returns the readings."""
    made = [0]

    def source(gain):
        made[0] += 1
        return made[0], -made[0], 2 * made[0]  # every measurement differs

    bus = mdl.FakeI2C()
    chip = bus.attach(mdl.HMC5883LModel(source=source, rdy_sticky=sticky, history=True))
    mag = drv.HMC5883L(bus, averaging=1, rate=drv.RATE_75HZ, sleep_ms=chip.sleep_ms)
    got = [mag.read_raw() for _ in range(10)]
    status = bytearray(1)
    bus.readfrom_mem_into(0x1E, 0x09, status)
    if sticky:
        assert status[0] & 1, "the model's RDY was cleared"
    assert len(set(got)) == 10, got
    return got


if __name__ == "__main__":
    import hmc5883l
    import hmc5883l_model

    try:
        check(hmc5883l, hmc5883l_model)
    except AssertionError as e:
        print("FAIL", e)
        sys.exit(1)
    print("ok")
