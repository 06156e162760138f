"""HMAC-SHA256 (RFC 2104) over hashlib.sha256, for the board and the host alike.

    import hmac256                          # on the host: from magfuse.fw import hmac256
    key = hmac256.Key(b"site key bytes")    # the padded keys are computed once
    key.digest(msg)                         # 32 bytes, equal to CPython's hmac.new(k, msg, "sha256")
    key.tag(msg, 12)                        # the first 12 bytes: a truncated tag (RFC 2104, section 5)
    hmac256.equal(a, b)                     # comparison that takes the same time wherever a and b differ

MicroPython has hashlib.sha256 (the ESP32 port's is mbedtls', the unix port's its own) but no hmac module
and no hash .copy(), so each digest hashes the two padded keys afresh: four SHA-256 blocks for a message
of up to 55 bytes. tests/vectors/beacon.json holds this module to CPython's hmac under both interpreters.
"""

import hashlib

BLOCK = 64  # SHA-256's block size in bytes
DIGEST = 32


class Key:
    """An HMAC-SHA256 key (bytes of any length; longer than a block it is hashed first, as RFC 2104 says)."""

    def __init__(self, key):
        key = bytes(key)
        if len(key) > BLOCK:
            key = hashlib.sha256(key).digest()
        key = key + bytes(BLOCK - len(key))
        self._ipad = bytes(b ^ 0x36 for b in key)
        self._opad = bytes(b ^ 0x5C for b in key)

    def digest(self, msg):
        """HMAC-SHA256(key, msg): 32 bytes."""
        h = hashlib.sha256(self._ipad)
        h.update(msg)
        inner = h.digest()
        h = hashlib.sha256(self._opad)
        h.update(inner)
        return h.digest()

    def tag(self, msg, n):
        """The first n bytes of digest(msg)."""
        return self.digest(msg)[:n]


def equal(a, b):
    """a == b for two byte strings, looking at every byte whatever the first difference (no early exit)."""
    if len(a) != len(b):
        return False
    d = 0
    for i in range(len(a)):
        d |= a[i] ^ b[i]
    return d == 0
