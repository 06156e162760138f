"""The host link over the board's USB serial port (the REPL UART), as raw bytes.

On the ESP32 and on the unix port alike, stdin/stdout are the serial line: `sys.stdin.buffer` is polled
so the main loop never blocks, and Ctrl-C is disabled (micropython.kbd_intr(-1)) so a 0x03 byte inside a
binary frame does not interrupt the firmware. release() enables it again (the REPL command: mpremote then
reaches the raw REPL with its Ctrl-C, Ctrl-A).
"""

import select
import sys

try:
    import micropython

    micropython.kbd_intr(-1)
except (ImportError, AttributeError):
    micropython = None

_CTRL_C = 3


class StdioLink:
    """read() fills one buffer allocated here, byte by byte through one 1-byte buffer (a board's stdin
    read(n) blocks for all n bytes, and nothing says how many wait), so reading allocates nothing per byte;
    it returns a memoryview of that buffer, valid until the next read()."""

    def __init__(self, size=256):
        self._in = sys.stdin.buffer
        self._out = sys.stdout.buffer
        self._poll = select.poll()
        self._poll.register(sys.stdin, select.POLLIN)
        self._buf = bytearray(size)
        self._view = memoryview(self._buf)
        self._one = bytearray(1)

    def _ready(self, ms):
        for _ in self._poll.ipoll(ms):  # ipoll: no list allocated per call
            return True
        return False

    def wait(self, ms):
        """Wait up to ms for input; True when bytes are ready to read."""
        return self._ready(ms)

    def read(self, limit=256):
        """The bytes available now (at most limit and the buffer's size), empty if none."""
        buf, one = self._buf, self._one
        limit = min(limit, len(buf))
        n = 0
        while n < limit and self._ready(0):
            if not self._in.readinto(one):
                break
            buf[n] = one[0]
            n += 1
        return self._view[:n]

    def release(self):
        """Ctrl-C interrupts again: the line goes back to the REPL."""
        if micropython is not None:
            micropython.kbd_intr(_CTRL_C)

    def write(self, buf):
        self._out.write(buf)
        if hasattr(self._out, "flush"):
            self._out.flush()
