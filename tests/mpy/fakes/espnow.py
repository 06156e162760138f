"""Import-test stand-in for the ESP32 `espnow` module: one scripted beacon, peers_table as documented."""


class ESPNow:
    def __init__(self):
        self.peers_table = {}
        self.peers = []
        self.sent = []

    def active(self, on=None):
        return True

    def add_peer(self, mac, *args, **kwargs):
        self.peers.append(mac)

    def send(self, mac, msg, sync=True):
        self.sent.append((mac, msg))
        return True

    def irecv(self, timeout_ms=None):
        mac = b"\x24\x0a\xc4\x00\x00\x09"
        self.peers_table[mac] = [-61, 0]
        return [mac, bytearray(b"MB\x01\x03\x07\x00\x00\x00")]
