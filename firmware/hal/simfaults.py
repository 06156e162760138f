"""Faults of the simulated hardware, injected (docs/simulator.md, "Faults"): the sim HAL asks here before
each I2C transfer, ESP-NOW send or receive, and at every call whether the board resets now. The plan is
read again at each boot; the generator's state and the boot time say what is behind a board that reset.

The plan is a JSON object in MAGFUSE_SIM_FAULTS (SimBoard(faults=...) sets it); times are board
milliseconds since power-on (the simulated board's clock, which runs on across its resets):

    {"seed": 1,
     "i2c_error_rate": 0.01, "i2c_burst": 3,   # a transfer fails with this probability, then burst - 1 more
     "mag_outages": [[4000, 5000]],            # [start, duration]: the magnetometer does not answer (ENODEV)
     "mag_rdy_sticky": true,                   # the HMC5883L's RDY bit never clears on a data read
     "espnow_send_error_rate": 0.05,           # OSError ESP_ERR_ESPNOW_NO_MEM from a send
     "espnow_recv_error_rate": 0.05,           # ... from a receive
     "resets_at_ms": [20000],                  # the board resets (main.py runs again, its files kept)
     "i2c_hangs_at_ms": [9000]}                # an I2C transfer that never ends: only the watchdog helps

A fault raises what the ESP32 port raises: OSError(ETIMEDOUT) for a failed transfer (the bus timeout),
OSError(ENODEV) for a device that does not ACK, OSError(-12291, "ESP_ERR_ESPNOW_NO_MEM") from espnow.
Every fault injected is reported to the world server (FAULT kind), which counts them for the host.
"""

import json

ESP_ERR_ESPNOW_NO_MEM = -12291  # -(ESP_ERR_ESPNOW_BASE 0x3000 + 3), as modespnow.c raises it
_ETIMEDOUT = 110
_ENODEV = 19
_KEYS = (
    "seed",
    "i2c_error_rate",
    "i2c_burst",
    "mag_outages",
    "mag_rdy_sticky",
    "espnow_send_error_rate",
    "espnow_recv_error_rate",
    "resets_at_ms",
    "i2c_hangs_at_ms",
)


def _rate(spec, key):
    v = spec.get(key, 0)
    if type(v) not in (int, float) or not 0 <= v <= 1:
        raise ValueError("fault plan: " + key + " must be a probability 0..1, got " + repr(v))
    return v


def _times(spec, key):
    v = spec.get(key, [])
    for t in v:
        if type(t) is not int or t < 0:
            raise ValueError("fault plan: " + key + " must be a list of board ms >= 0, got " + repr(v))
    return sorted(v)


class Faults:
    """The plan, and a xorshift32 generator seeded from it (the same plan gives the same faults)."""

    def __init__(self, text, report, boot_ms=0, rng=None):
        spec = json.loads(text) if text else {}
        if type(spec) is not dict:
            raise ValueError("fault plan must be a JSON object")
        for k in spec:
            if k not in _KEYS:
                raise ValueError("fault plan: unknown key " + repr(k))
        self.report = report
        self._x = rng or (int(spec.get("seed", 1)) & 0xFFFFFFFF) or 0x9E3779B9
        self.i2c_rate = _rate(spec, "i2c_error_rate")
        self.burst = int(spec.get("i2c_burst", 1))
        if self.burst < 1:
            raise ValueError("fault plan: i2c_burst must be >= 1")
        self.outages = []
        for w in spec.get("mag_outages", []):
            if len(w) != 2 or type(w[0]) is not int or type(w[1]) is not int or w[0] < 0 or w[1] <= 0:
                raise ValueError(
                    "fault plan: mag_outages holds [start_ms, duration_ms] pairs, got " + repr(w)
                )
            self.outages.append((w[0], w[0] + w[1]))
        self.rdy_sticky = spec.get("mag_rdy_sticky", False) is True
        self.send_rate = _rate(spec, "espnow_send_error_rate")
        self.recv_rate = _rate(spec, "espnow_recv_error_rate")
        # A board that boots again after a reset has the events before its boot behind it.
        self.resets = [t for t in _times(spec, "resets_at_ms") if t > boot_ms]
        self.hangs = [t for t in _times(spec, "i2c_hangs_at_ms") if t > boot_ms]
        self._left = 0  # transfers still to fail in the current burst

    def _random(self):
        x = self._x
        x ^= (x << 13) & 0xFFFFFFFF
        x ^= x >> 17
        x ^= (x << 5) & 0xFFFFFFFF
        self._x = x
        return x / 4294967296.0

    def state(self):
        """The generator's state, carried across a reset (the faults after it go on from there)."""
        return self._x

    def reset_due(self, t_ms):
        """True once for each planned reset time reached: the board resets now."""
        if self.resets and self.resets[0] <= t_ms:
            self.resets.pop(0)
            self.report("reset")
            return True
        return False

    def hang_due(self, t_ms):
        if self.hangs and self.hangs[0] <= t_ms:
            self.hangs.pop(0)
            self.report("i2c_hang")
            return True
        return False

    def i2c(self, t_ms, addr):
        """Raise the OSError of a failing transfer to addr at board time t_ms, if one is planned."""
        if addr == 0x1E:
            for a, b in self.outages:
                if a <= t_ms < b:
                    self.report("mag_outage")
                    raise OSError(_ENODEV)
        if self._left:
            self._left -= 1
        elif self.i2c_rate and self._random() < self.i2c_rate:
            self._left = self.burst - 1
        else:
            return
        self.report("i2c_error")
        raise OSError(_ETIMEDOUT)

    def espnow(self, send):
        rate = self.send_rate if send else self.recv_rate
        if rate and self._random() < rate:
            self.report("espnow_send" if send else "espnow_recv")
            raise OSError(ESP_ERR_ESPNOW_NO_MEM, "ESP_ERR_ESPNOW_NO_MEM")
