"""Import-test stand-in for the ESP32 `espnow` module: one scripted beacon, peers_table as documented."""

MAX_DATA_LEN = 1470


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
        return [mac, bytearray(b"MB\x02\x03\x01\x00\x00\x00\x07\x00\x00\x00")]

    def recvinto(self, data, timeout_ms=None):
        # As modespnow.c: the peer, the message (the bytearray shrunk to it), rssi and the arrival stamp.
        msg = b"MB\x02\x03\x01\x00\x00\x00\x07\x00\x00\x00"
        buf = data[1]
        buf.extend(bytes(MAX_DATA_LEN - len(buf)))  # its whole allocation is usable again (len += free)
        if len(buf) != MAX_DATA_LEN:
            raise ValueError("invalid buffer length")
        data[0] = b"\x24\x0a\xc4\x00\x00\x09"
        buf[:] = msg  # then its length is the message's
        data[2] = -61
        data[3] = (1 << 30) + 1234  # mp_hal_ticks_ms() past the ticks wrap: the HAL masks it
        return len(msg)

    def any(self):
        return False
