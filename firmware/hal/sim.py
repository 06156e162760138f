"""The simulated hardware layer: the world simulator stands in for the radio and the magnetometer.

Never deployed to a board. The world server's address comes from the environment (MAGFUSE_SIM=host:port,
set by `magfuse sim board`); the serial link is the process's stdin/stdout, a pseudo-terminal on the host.
Time is virtual: sleeps and beacon waits move the board's clock on at once, so surveys run at host speed.
"""

import os
import socket
from binascii import unhexlify

from stdiolink import StdioLink

from hal.hmc5883l_model import FakeI2C, HMC5883LModel


class Board:
    def __init__(self, cfg):
        self.cfg = cfg
        addr = os.getenv("MAGFUSE_SIM")
        if not addr:
            raise OSError("hal sim: MAGFUSE_SIM=host:port of the world server is not set")
        host, port = addr.split(":")
        self._sock = socket.socket()
        self._sock.connect(socket.getaddrinfo(host, int(port))[0][-1])
        self._now = 0
        self.mac = unhexlify(self._ask("MAC " + str(cfg["id"])).split()[1])
        self.i2c = FakeI2C()
        self.chip = self.i2c.attach(HMC5883LModel(source=self._mag, clock_ms=self.ticks_ms))
        self.link = StdioLink()
        self.robot_uart = _RobotUart(self)

    def _ask(self, line):
        self._sock.write(line.encode() + b"\n")
        reply = self._sock.readline().decode().strip()
        if not reply or reply[0] == "E":
            raise OSError("hal sim: world server refused " + line + ": " + reply)
        return reply

    def _mag(self, gain):
        p = self._ask("MAG " + str(gain)).split()
        return int(p[1]), int(p[2]), int(p[3])

    def ticks_ms(self):
        return self._now

    def ticks_diff(self, a, b):
        return a - b

    def sleep_ms(self, ms):
        self._now += ms

    def send_beacon(self, msg):
        self._ask("SEND " + str(len(msg)))
        self._now += 1

    def recv_beacon(self, timeout_ms):
        p = self._ask("RECV " + str(self._now) + " " + str(timeout_ms)).split()
        if p[0] == "T":
            self._now += timeout_ms
            return None
        self._now = int(p[1])
        return unhexlify(p[5]), int(p[4])


class _RobotUart:
    """The robot's UART: lines go to the world server, which keeps them for the robot's side to read."""

    def __init__(self, board):
        self._board = board

    def write(self, buf):
        self._board._ask("RUART " + bytes(buf).decode().strip())
        return len(buf)
