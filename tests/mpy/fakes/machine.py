"""Import-test stand-in for the ESP32 `machine` module: records what the hardware layer asks of it."""

calls = []


class Pin:
    def __init__(self, n, *args, **kwargs):
        calls.append(("Pin", n))


class I2C:
    def __init__(self, bus_id, *, scl, sda, freq=400000, timeout=50000):
        calls.append(("I2C", bus_id, freq))
