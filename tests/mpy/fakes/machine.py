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


PWRON_RESET = 1  # the ESP32 port's values (modmachine.c)
HARD_RESET = 2
WDT_RESET = 3
DEEPSLEEP_RESET = 4
SOFT_RESET = 5


def reset_cause():
    return WDT_RESET


class WDT:
    def __init__(self, id=0, timeout=5000):
        calls.append(("WDT", timeout))
        self.fed = 0

    def feed(self):
        self.fed += 1


class Timer:
    PERIODIC = 1
    ONE_SHOT = 0

    def __init__(self, id):
        self.callback = None

    def init(self, *, period, mode, callback):
        calls.append(("Timer", period, mode))
        self.callback = callback
