"""The host link over the board's USB serial port (the REPL UART), as raw bytes.

On the ESP32 and on the unix port alike, stdin/stdout are the serial line: `sys.stdin.buffer` is polled
so the main loop never blocks, and Ctrl-C is disabled (micropython.kbd_intr(-1)) so a 0x03 byte inside a
binary frame does not interrupt the firmware.
"""

import select
import sys

try:
    import micropython

    micropython.kbd_intr(-1)
except (ImportError, AttributeError):
    pass


class StdioLink:
    def __init__(self):
        self._in = sys.stdin.buffer
        self._out = sys.stdout.buffer
        self._poll = select.poll()
        self._poll.register(sys.stdin, select.POLLIN)

    def wait(self, ms):
        """Wait up to ms for input; True when bytes are ready to read."""
        return bool(self._poll.poll(ms))

    def read(self, limit=256):
        """The bytes available now (one at a time: a board's read(n) would block for all n), b"" if none."""
        out = bytearray()
        while len(out) < limit and self._poll.poll(0):
            b = self._in.read(1)
            if not b:
                break
            out.extend(b)
        return bytes(out)

    def write(self, buf):
        self._out.write(buf)
        if hasattr(self._out, "flush"):
            self._out.flush()
