"""The simulated hardware layer: the world simulator stands in for the radio and the magnetometer.

Never deployed to a board. The world server's address comes from the environment (MAGFUSE_SIM=host:port,
set by `magfuse sim board`); the serial link is the process's stdin/stdout, a pseudo-terminal on the host.

The board is held to its profile (boardprofile, docs/board-profiles.md), no kinder than an ESP32_GENERIC:

* **Clock.** Board time is virtual: sleeps and radio waits move it on at once, so surveys run at host
  speed; while the firmware waits for the host it follows the wall clock; and the firmware's own work is
  charged at the profile's cpu_slowdown times the time it takes here (MAGFUSE_SIM_SLOWDOWN overrides, 0
  turns it off), so an inference or a long loop costs board time as on the board. ticks_ms() wraps at the
  profile's period (2**30) and starts MAGFUSE_SIM_TICKS_START ms into it, by default five minutes before the
  wrap: firmware that adds to a tick without ticks_add breaks here as on a board after 12.4 days.
* **ESP-NOW.** The world server keeps the board's receive ring (its size and drop-newest rule): beacons
  arrive in board time whether or not the firmware reads, and recv_beacon() reads the oldest first, with
  its arrival tick. drain_beacons() empties it. MAGFUSE_SIM_NO_DRAIN=1 makes drain_beacons() do nothing (a
  fault to show what stale beacons do; tests only).
* **UART.** Bytes from the host arrive at the line's baud rate into a receive buffer of uart_rx_bytes,
  counted in board time from when the board last looked at the line or last wrote (the host answers what
  it read); what finds the buffer full is lost, as on the board. A write blocks for the bytes beyond the
  UART's 128-byte transmit FIFO.
* **Flash.** flash_write() charges what a file write costs the board's SPI flash: a page program for every
  256 bytes (or part) written, and a sector erase each time the file's data crosses into a new 4096-byte
  filesystem block (LittleFS erases a block before it programs it), at the profile's typical times. The
  CPU runs no Python code meanwhile, but the line goes on delivering: a 45 ms erase lets ~520 bytes arrive.
* **Watchdog and resets.** feed() is the main loop's; a board whose clock runs WATCHDOG_MS past the last
  feed resets, as machine.WDT resets a hung ESP32. A reset writes the clock and its cause to
  MAGFUSE_SIM_STATE and raises SystemExit(RESET_EXIT) (the firmware's `except Exception` does not stop
  it) out of whatever hardware call the firmware is in; the process ends, and magfuse.sim.reboot starts
  main.py again in a fresh interpreter, with the files kept and the clock running on (reset_cause()).
* **Faults.** MAGFUSE_SIM_FAULTS holds a plan of injected faults (hal/simfaults.py, docs/simulator.md):
  I2C errors, a magnetometer outage or a sticky RDY bit, ESP-NOW errors, resets, a hung I2C transfer.
"""

import json
import os
import select
import socket
import sys
import time
from binascii import unhexlify

import boardprofile
from hal import WATCHDOG_MS
from hal.hmc5883l_model import FakeI2C, HMC5883LModel

_TX_FIFO = 128  # bytes the ESP32 UART takes without blocking (its hardware FIFO)
_CHARGE_CAP_US = 5000  # one stretch of host time charged at most this much (a descheduled process)


RESET_EXIT = 75  # the exit status of a simulated board that resets (magfuse.sim.reboot starts it again)


def _power_state():
    """What survives a reset (MAGFUSE_SIM_STATE, written at the reset): the clock since power-on, why the
    reset came, the fault plan's generator state."""
    path = os.getenv("MAGFUSE_SIM_STATE")
    try:
        with open(path) as f:
            return json.loads(f.read())
    except (OSError, TypeError, ValueError):
        return {"t": 0.0, "cause": "power", "rng": None}


def _env_int(name, default):
    v = os.getenv(name)
    return default if v is None or v == "" else int(v)


class Board:
    def __init__(self, cfg):
        self.cfg = cfg
        self.profile = boardprofile.get(os.getenv("MAGFUSE_SIM_PROFILE") or boardprofile.DEFAULT)
        addr = os.getenv("MAGFUSE_SIM")
        if not addr:
            raise OSError("hal sim: MAGFUSE_SIM=host:port of the world server is not set")
        host, port = addr.split(":")
        self._sock = socket.socket()
        self._sock.connect(socket.getaddrinfo(host, int(port))[0][-1])
        self._period = self.profile["ticks_period_ms"]
        self._start = _env_int("MAGFUSE_SIM_TICKS_START", self._period - 300000) % self._period
        self._slow = _env_int("MAGFUSE_SIM_SLOWDOWN", self.profile["cpu_slowdown"])
        self._drain = os.getenv("MAGFUSE_SIM_NO_DRAIN") != "1"
        p = self.profile
        self._fs_block = p["fs_block_bytes"]
        self._page = p["flash_page_bytes"]
        self._erase_ms = p["flash_sector_erase_ms"]
        self._program_ms = p["flash_page_program_ms"]
        # Board time since power-on in ms, unwrapped, as a float (always one heap object, so a long run's
        # heap does not grow when a count of microseconds outgrows the 32-bit port's small ints). It runs on
        # across a reset (the world's clock); ticks_ms() starts again at each boot, as on the board.
        self._power = _power_state()
        self._t = float(self._power["t"])
        self._boot_t = int(self._t)
        self._mark = time.ticks_us()
        self._dead = False
        self._fed = self._t
        self._wdt = WATCHDOG_MS
        self._faults = None
        plan = os.getenv("MAGFUSE_SIM_FAULTS")
        if plan:
            from hal.simfaults import Faults

            self._faults = Faults(plan, self._report, self._boot_t, self._power["rng"])
        self.mac = unhexlify(self._ask("MAC " + str(cfg["id"])).split()[1])
        bus = FakeI2C()
        sticky = self._faults is not None and self._faults.rdy_sticky
        self.chip = bus.attach(HMC5883LModel(source=self._mag, clock_ms=self._ms, rdy_sticky=sticky))
        self.i2c = _TimedI2C(self, bus, cfg["i2c"]["freq"])
        self.link = SimUart(self)
        self.robot_uart = _RobotUart(self)

    # ------------------------------------------------------------------------------------- the clock

    def _enter(self):
        """Charge the firmware's work since the last hardware call, at the board's speed; reset the board
        when the watchdog has run out or a reset is planned for now."""
        w = time.ticks_us()
        if self._slow:
            self._t += self._slow * min(time.ticks_diff(w, self._mark), _CHARGE_CAP_US) / 1000
        self._check()

    def _check(self):
        if self._dead:
            raise SystemExit(RESET_EXIT)  # every hardware call after the reset ends the firmware's run
        if self._wdt and self._t - self._fed > self._wdt:
            self._reset("watchdog")
        f = self._faults
        if f is not None and f.resets and f.reset_due(int(self._t)):
            self._reset("reset")

    def _reset(self, cause):
        state = {"t": self._t, "cause": cause, "rng": self._faults.state() if self._faults else None}
        with open(os.getenv("MAGFUSE_SIM_STATE") or "sim-state.json", "w") as f:
            f.write(json.dumps(state))
        self._dead = True
        try:
            self._sock.close()
        except OSError:
            pass
        raise SystemExit(RESET_EXIT)

    def _report(self, kind):
        self._ask("FAULT " + kind)

    # ------------------------------------------------------------------------------ watchdog, reset

    def feed(self):
        """Feed the watchdog (the main loop's, once a turn)."""
        self._fed = self._t

    def release(self):
        """The firmware leaves for the REPL: no watchdog there."""
        self._wdt = 0

    def reset_cause(self):
        """Why this boot: "power", "watchdog" or "reset" (a planned reset of the fault plan)."""
        return self._power["cause"]

    def _leave(self):
        self._mark = time.ticks_us()  # the hardware layer's own time here is not the firmware's work

    def _ms(self):
        return int(self._t)

    def _set_ms(self, ms):
        if ms > self._t:
            self._t = float(ms)

    def ticks_ms(self):
        self._enter()
        t = (self._start + int(self._t) - self._boot_t) % self._period
        self._leave()
        return t

    def ticks_diff(self, a, b):
        p = self._period
        if not (0 <= a < p and 0 <= b < p):
            # A tick the board never returns (one added to with + instead of ticks_add): time.ticks_diff
            # on the board gives garbage for it (a 32-bit port prints -67878376 for ticks_diff(2**30 + 5,
            # 0)); so does this, a large negative value, so a deadline computed that way misbehaves here too.
            return -(p >> 4)
        half = p >> 1
        return ((a - b + half) % p) - half

    def ticks_add(self, t, delta):
        return (t + delta) % self._period

    def _wrap(self, ms):
        return (self._start + ms - self._boot_t) % self._period

    def sleep_ms(self, ms):
        self._enter()
        self._t += ms
        self._leave()

    # ------------------------------------------------------------------------------------ the flash

    def flash_write(self, f, buf):
        """f.write(buf) on the board's flash: the board's clock moves on by a page program per 256 bytes
        (or part) written and a sector erase per filesystem block the file's data enters (by f.tell()
        before and after, so a file's first write erases its first block)."""
        self._enter()
        start = f.tell()
        n = f.write(buf)
        end = f.tell()
        blk = self._fs_block
        erases = (end + blk - 1) // blk - (start + blk - 1) // blk
        pages = (end - start + self._page - 1) // self._page
        self._t += erases * self._erase_ms + pages * self._program_ms
        self._leave()
        return n

    # ------------------------------------------------------------------------------------ the world

    def _ask(self, line):
        self._sock.write(line.encode() + b"\n")
        reply = self._sock.readline().decode().strip()
        if not reply or reply[0] == "E":
            raise OSError("hal sim: world server refused " + line + ": " + reply)
        return reply

    def _mag(self, gain):
        p = self._ask("MAG " + str(gain)).split()
        return int(p[1]), int(p[2]), int(p[3])

    def send_beacon(self, msg):
        self._enter()
        if self._faults is not None:
            self._faults.espnow(True)
        p = self._ask("SEND " + str(self._ms()) + " " + str(len(msg))).split()
        self._set_ms(int(p[1]) + 1)
        self._leave()

    def recv_beacon(self, timeout_ms):
        """(msg, rssi_dbm, arrival tick) of the oldest beacon received and not yet read, or None."""
        self._enter()
        if self._faults is not None:
            self._faults.espnow(False)
        p = self._ask("RECV " + str(self._ms()) + " " + str(timeout_ms)).split()
        if p[0] == "T":
            self._set_ms(int(p[1]))
            self._leave()
            return None
        self._set_ms(int(p[2]))
        self._leave()
        return unhexlify(p[6]), int(p[5]), self._wrap(int(p[1]))

    def drain_beacons(self):
        """Drop every beacon received and not yet read; returns how many."""
        if not self._drain:
            return 0
        self._enter()
        p = self._ask("DRAIN " + str(self._ms())).split()
        self._set_ms(int(p[2]))
        self._leave()
        return int(p[1])

    def scan_aps(self):
        """[(bssid, channel, rssi dBm)] of the building's access points one scan heard where the robot is.
        The world server takes the scan's time (each channel's dwell, magfuse.sim.aps) on the board's clock,
        and hears no beacon meanwhile: the radio is off the ESP-NOW channel, as a board's is."""
        self._enter()
        p = self._ask("SCAN " + str(self._ms())).split()
        self._set_ms(int(p[1]))
        data = unhexlify(p[3]) if len(p) > 3 else b""
        out = []
        for o in range(0, len(data), 8):
            r = data[o + 7]
            out.append((data[o : o + 6], data[o + 6], r - 256 if r > 127 else r))
        self._leave()
        return out


class SimUart:
    """The host link as the board's UART0 receives it: baud-rate arrival into a bounded buffer."""

    def __init__(self, board):
        self._b = board
        self._in = sys.stdin.buffer
        self._out = sys.stdout.buffer
        self._poll = select.poll()
        self._poll.register(sys.stdin, select.POLLIN)
        p = board.profile
        self._cap = p["uart_rx_bytes"]
        self._byte_ms = 10 * 1000 / p["uart_baud"]  # start + 8 data + stop bits
        self._rx = bytearray(self._cap)  # what the board's receive ring holds
        self._rx_n = 0
        self._wire = bytearray()  # bytes the host has sent that are still on the line
        self._next = 0.0  # board time (ms) the next byte on the line completes
        self._seen = 0.0  # board time the board last looked at the line (or wrote to it)
        self.dropped = 0
        self._one = bytearray(1)
        self._backlog = False  # the host's side may hold more bytes than the line has delivered

    def _pull(self, horizon):
        """Take from the host's side the bytes that arrive by board time `horizon`; the rest stay there,
        still on the line. Bytes the host wrote while the line was idle start arriving when the board last
        looked at it (or wrote to it: the host answers what it read). A byte whose time has already come
        goes straight to the receive buffer (or is lost), so `_wire` holds only bytes still to arrive: a
        long stretch of board time (a flash erase) does not pile the line's bytes up on the heap."""
        one = self._one
        now = self._b._t
        while True:
            if self._wire or self._backlog:
                t = self._next + len(self._wire) * self._byte_ms  # the line is busy: the next byte follows
            else:
                t = max(self._next, self._seen + self._byte_ms)
            if t > horizon:
                break
            if not self._poll.poll(0):
                self._backlog = False
                break
            # One byte at a time: a stream's readinto waits until it has filled the whole buffer.
            if not self._in.readinto(one):
                self._backlog = False
                break
            self._backlog = True
            if not self._wire and t <= now:
                self._put(one[0])
                self._next = t + self._byte_ms
                continue
            if not self._wire:
                self._next = t
            self._wire.extend(one)
        self._seen = now

    def _put(self, byte):
        if self._rx_n < self._cap:
            self._rx[self._rx_n] = byte
            self._rx_n += 1
        else:
            self.dropped += 1  # the receive buffer is full: this byte is lost, as on the board

    def _arrive(self):
        """Move the bytes whose arrival time has come from the line into the receive buffer."""
        now = self._b._t
        wire = self._wire
        k = 0
        while k < len(wire) and self._next <= now:
            self._put(wire[k])
            k += 1
            self._next += self._byte_ms
        if k:
            self._wire = wire[k:]

    def _service(self, horizon):
        self._arrive()
        self._pull(horizon)
        self._arrive()

    def wait(self, ms):
        """Wait up to ms for input; True when bytes are ready to read."""
        b = self._b
        b._enter()
        self._service(b._t + ms)
        if not self._rx_n and not self._wire and not self._backlog:
            t0 = time.ticks_ms()
            self._poll.poll(ms)  # nothing on the line: the board idles in real time
            b._t += min(ms, max(0, time.ticks_diff(time.ticks_ms(), t0)))
            self._service(b._t + ms)
        if not self._rx_n and self._wire and self._next <= b._t + ms:
            b._t = self._next  # the first byte is on its way: wait for it
            self._arrive()
        b._leave()
        return self._rx_n > 0

    def read(self, limit=256):
        """The bytes the receive buffer holds now (at most limit), as one bytes object."""
        b = self._b
        b._enter()
        self._service(b._t)
        n = min(self._rx_n, limit)
        out = bytes(self._rx[:n])
        self._rx[: self._rx_n - n] = self._rx[n : self._rx_n]
        self._rx_n -= n
        b._leave()
        return out

    def write(self, buf):
        b = self._b
        b._enter()
        self._service(b._t)
        self._out.write(buf)
        if hasattr(self._out, "flush"):
            self._out.flush()
        n = len(buf)
        if n > _TX_FIFO:
            b._t += (n - _TX_FIFO) * self._byte_ms  # the write blocks until the FIFO takes the rest
        self._pull(b._t)
        self._seen = b._t  # the host answers what it has just read: nothing it sends comes earlier
        b._leave()


class _TimedI2C:
    """The I2C bus: the register model's own work is not the board's; the bus time is (9 bits a byte,
    address and register bytes included, at the configured clock)."""

    def __init__(self, board, bus, freq):
        self._b = board
        self._bus = bus
        self._bit_ms = 1000 / freq

    def _timed(self, nbytes, fn, *args):
        b = self._b
        b._enter()
        f = b._faults
        try:
            if f is not None and args:
                if f.hangs and f.hang_due(int(b._t)):
                    b._t += b._wdt + 1000  # a transfer that never ends: the clock runs on to the watchdog
                    b._check()
                f.i2c(int(b._t), args[0])
            return fn(*args)
        finally:
            b._t += (nbytes + 2) * 9 * self._bit_ms
            b._leave()

    def readfrom_mem(self, addr, reg, n, *args):
        return self._timed(n, self._bus.readfrom_mem, addr, reg, n, *args)

    def readfrom_mem_into(self, addr, reg, buf, *args):
        return self._timed(len(buf), self._bus.readfrom_mem_into, addr, reg, buf, *args)

    def writeto_mem(self, addr, reg, buf, *args):
        return self._timed(len(buf), self._bus.writeto_mem, addr, reg, buf, *args)

    def readfrom(self, addr, n, *args):
        return self._timed(n, self._bus.readfrom, addr, n, *args)

    def readfrom_into(self, addr, buf, *args):
        return self._timed(len(buf), self._bus.readfrom_into, addr, buf, *args)

    def writeto(self, addr, buf, *args):
        return self._timed(len(buf), self._bus.writeto, addr, buf, *args)

    def __getattr__(self, name):  # anything else of the fake bus (attach, the chip models)
        return getattr(self._bus, name)

    def scan(self):
        return self._timed(0, self._bus.scan)


class _RobotUart:
    """The robot's UART: lines go to the world server, which keeps them for the robot's side to read.
    A write takes the line's time for what the 128-byte FIFO does not take at once."""

    def __init__(self, board):
        self._board = board
        self._byte_ms = 10 * 1000 / board.cfg["robot_uart"]["baud"]

    def write(self, buf):
        b = self._board
        b._enter()
        b._ask("RUART " + bytes(buf).decode().strip())
        if len(buf) > _TX_FIFO:
            b._t += (len(buf) - _TX_FIFO) * self._byte_ms
        b._leave()
        return len(buf)
