"""The ESP32 hardware layer (MicroPython v1.29 ESP32 port: machine, network, espnow)."""

import time

import espnow
import machine
import network
from stdiolink import StdioLink

BROADCAST = b"\xff" * 6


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
        if cfg["role"] == "anchor":
            self.now.add_peer(BROADCAST)
        i = cfg["i2c"]
        self.i2c = machine.I2C(i["id"], scl=machine.Pin(i["scl"]), sda=machine.Pin(i["sda"]), freq=i["freq"])
        self.link = StdioLink()
        r = cfg["robot_uart"]  # positions for the robot's controller ($MFPOS lines)
        self.robot_uart = machine.UART(r["id"], baudrate=r["baud"], tx=r["tx"], rx=r["rx"])

    def ticks_ms(self):
        return time.ticks_ms()

    def ticks_diff(self, a, b):
        return time.ticks_diff(a, b)

    def sleep_ms(self, ms):
        time.sleep_ms(ms)

    def send_beacon(self, msg):
        self.now.send(BROADCAST, msg, False)

    def recv_beacon(self, timeout_ms):
        # peers_table is updated only when a message is read, so the RSSI read right after irecv() is
        # this beacon's. irecv() reuses its buffers; the mac is copied to key the table.
        mac, msg = self.now.irecv(timeout_ms)
        if mac is None or msg is None:
            return None
        return bytes(msg), self.now.peers_table[bytes(mac)][0]
