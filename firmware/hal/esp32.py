"""The ESP32 hardware layer (MicroPython v1.29 ESP32 port: machine, network, espnow).

The watchdog (machine.WDT, WATCHDOG_MS) starts with the board and cannot be stopped; the main loop feeds
it (feed()). When the firmware leaves for the REPL (release(), the REPL command) a timer feeds it instead,
so that mpremote has the board for as long as it needs.
"""

import time

import espnow
import machine
import network
from hal import WATCHDOG_MS
from stdiolink import StdioLink

BROADCAST = b"\xff" * 6
_TICKS_MASK = 0x3FFFFFFF  # time.ticks_ms() is mp_hal_ticks_ms() modulo 2**30 (the received stamp is not)
_CAUSES = {
    machine.PWRON_RESET: "power",
    machine.HARD_RESET: "reset",
    machine.WDT_RESET: "watchdog",
    machine.DEEPSLEEP_RESET: "deepsleep",
    machine.SOFT_RESET: "soft",
}


class Board:
    def __init__(self, cfg):
        self.cfg = cfg
        # ESP-NOW needs an active Wi-Fi interface (not a connection); every node must share one channel.
        self.sta = network.WLAN(network.WLAN.IF_STA)
        self.sta.active(True)
        self.sta.disconnect()
        self.sta.config(channel=cfg["channel"])
        self.sta.config(txpower=cfg["tx_power_dbm"])
        self.sta.config(pm=network.WLAN.PM_NONE)  # power saving would drop beacons
        self.mac = bytes(self.sta.config("mac"))
        self.now = espnow.ESPNow()
        self.now.active(True)
        # recvinto fills [mac, msg, rssi, arrival ticks] in place: no allocation per beacon read.
        self._rx = [None, bytearray(espnow.MAX_DATA_LEN), 0, 0]
        if cfg["role"] == "anchor":
            self.now.add_peer(BROADCAST)
        i = cfg["i2c"]
        self.i2c = machine.I2C(i["id"], scl=machine.Pin(i["scl"]), sda=machine.Pin(i["sda"]), freq=i["freq"])
        self.link = StdioLink()
        r = cfg["robot_uart"]  # positions for the robot's controller ($MFPOS lines)
        self.robot_uart = machine.UART(r["id"], baudrate=r["baud"], tx=r["tx"], rx=r["rx"])
        self._cause = _CAUSES.get(machine.reset_cause(), "reset")
        self._timer = None
        self.wdt = machine.WDT(timeout=WATCHDOG_MS)  # last: a board that fails to start is not fed

    def feed(self):
        """Feed the watchdog: the main loop's, once a turn."""
        self.wdt.feed()

    def release(self):
        """The firmware leaves for the REPL: Ctrl-C interrupts again, and a timer feeds the watchdog."""
        self.link.release()
        wdt = self.wdt
        self._timer = machine.Timer(0)
        self._timer.init(period=WATCHDOG_MS // 4, mode=machine.Timer.PERIODIC, callback=lambda t: wdt.feed())

    def reset_cause(self):
        """Why this boot: "power", "reset", "watchdog", "deepsleep" or "soft" (machine.reset_cause())."""
        return self._cause

    def ticks_ms(self):
        return time.ticks_ms()

    def ticks_diff(self, a, b):
        return time.ticks_diff(a, b)

    def ticks_add(self, t, delta):
        return time.ticks_add(t, delta)

    def sleep_ms(self, ms):
        time.sleep_ms(ms)

    def flash_write(self, f, buf):
        """f.write(buf): the filesystem on the SPI flash (the simulated board charges its time here)."""
        return f.write(buf)

    def send_beacon(self, msg):
        self.now.send(BROADCAST, msg, False)

    def recv_beacon(self, timeout_ms):
        """(msg, rssi_dbm, arrival tick) of the oldest beacon in ESP-NOW's receive ring, or None.

        The ring (espnow.config rxbuf) keeps packets in arrival order and drops new ones when full; the
        driver stamps each with its RSSI and mp_hal_ticks_ms() on arrival (modespnow.c recv_cb), so a
        beacon read late still says when and how strong it was heard."""
        rx = self._rx
        if not self.now.recvinto(rx, timeout_ms):
            return None
        return bytes(rx[1]), rx[2], rx[3] & _TICKS_MASK

    def drain_beacons(self):
        """Drop every beacon received and not yet read; returns how many."""
        n = 0
        while self.now.any():
            self.now.recvinto(self._rx, 0)
            n += 1
        return n

    def scan_aps(self):
        """[(bssid, channel, rssi dBm)] of the access points one scan of the STA interface heard.

        network.WLAN.scan() blocks until the scan is done: ESP-IDF's default active scan, up to 120 ms on
        each of channels 1..11 (docs/hardware.md, "Wi-Fi scans"), so the watchdog is fed first. The radio
        leaves the ESP-NOW channel for the channels it scans: beacons sent meanwhile are not heard, and
        the channel is set again after, so ESP-NOW goes on where the anchors are."""
        self.wdt.feed()
        try:
            found = self.sta.scan()  # (ssid, bssid, channel, RSSI, security, hidden) each
        finally:
            self.sta.config(channel=self.cfg["channel"])
        out = []
        for ap in found:
            out.append((bytes(ap[1]), ap[2], ap[3]))
        return out
