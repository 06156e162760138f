"""Import-test stand-in for the ESP32 `machine` module: records what the hardware layer asks of it."""

calls = []


class Pin:
    def __init__(self, n, *args, **kwargs):
        calls.append(("Pin", n))


class I2C:
    def __init__(self, bus_id, *, scl, sda, freq=400000, timeout=50000):
        calls.append(("I2C", bus_id, freq))


class UART:
    def __init__(self, uart_id, baudrate=9600, *, tx=None, rx=None, **kwargs):
        calls.append(("UART", uart_id, baudrate, tx, rx))
        self.written = b""

    def write(self, buf):
        self.written += bytes(buf)
        return len(buf)
