"""A rogue transmitter in the simulated world: an ESP32 that poses as an anchor (docs/simulator.md, "Rogue").

    Rogue("replay", anchor_id=1, x=2.0, y=1.8, power_dbm=-30.0, rate_hz=200.0, lag_s=60.0)
    Rogue("spoof", anchor_id=1, x=2.0, y=1.8)        # fresh counters, a made-up tag (it has no key)
    Rogue("unsigned", anchor_id=1, x=2.0, y=1.8)     # fresh counters, no tag
    WorldServer("room", site_key=key, rogues=[...])  # or SimBoard(..., rogues=[...])

It beacons at rate_hz from (x, y, z), heard at the node with the anchors' log-distance law and wall
losses at its own power_dbm at 1 m (RadioModel.source_rssi), per-beacon noise and packet loss as theirs,
into the same receive ring. What it sends:

* "replay": the anchor's own beacons, byte for byte (signed with the site key when the site has one),
  recorded lag_s before they are played back: the anchor's counter of lag_s ago;
* "spoof": the anchor's id with a counter ahead of the anchor's and 12 random bytes for a tag;
* "unsigned": the anchor's id with a counter ahead of the anchor's and no tag.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from magfuse.fw import beacon

MODES = ("replay", "spoof", "unsigned")


@dataclass(frozen=True)
class Rogue:
    mode: str
    anchor_id: int
    x: float
    y: float
    z: float = 1.0
    power_dbm: float = -30.0  # RSSI at 1 m: -30 dBm is a node right next to an ESP32 at full power
    rate_hz: float = 200.0
    lag_s: float = 60.0  # replay only: how long before playback the beacons were recorded

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"a rogue's mode is one of {', '.join(MODES)}, not {self.mode!r}")
        if not 1 <= self.anchor_id <= 254:
            raise ValueError(f"a rogue poses as an anchor id 1..254, not {self.anchor_id}")
        vals = (self.x, self.y, self.z, self.power_dbm, self.rate_hz, self.lag_s)
        if not all(np.isfinite(vals)) or self.rate_hz <= 0 or self.lag_s < 0:
            raise ValueError(
                "a rogue's position and power are finite, its rate above 0 and its lag 0 or more"
            )

    def message(self, k: int, counter_now: tuple[int, int], counter_then: tuple[int, int], key, rng) -> bytes:
        """Its k-th transmission, when the anchor's counter is counter_now and was counter_then lag_s ago."""
        if self.mode == "replay":
            return beacon.pack(self.anchor_id, counter_then[0], counter_then[1], key)
        boot, seq = counter_now
        head = beacon.pack(self.anchor_id, boot, min(seq + 1 + k, beacon.COUNTER_LIMIT - 1))
        return head if self.mode == "unsigned" else head + rng.bytes(beacon.TAG)
