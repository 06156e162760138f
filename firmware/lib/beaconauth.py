"""The mobile node's beacon check: which beacons it may use, and a count of the ones it drops.

    gate = beaconauth.Gate(boardcfg.site_key(cfg), board.ticks_diff)   # key None: an unauthenticated site
    aid = gate.accept(msg, arrival_tick)     # the anchor id, or None for a beacon to drop (counted)
    gate.counts()                            # {"beacon_accepted": ..., "beacon_forged": ..., ...}: STATUS

At a site with a key (docs/protocol.md, "Beacons") a beacon is used only when it is signed, its counter
(boot, seq) is newer than every beacon of that anchor accepted so far, and its tag is the HMAC of its
header. The counter is compared first, as IPsec's anti-replay check is (RFC 4303, 3.4.3), so a flood of
replays costs no hashing; an anchor's state moves only on a beacon whose tag is right, so a forger cannot
push the counter ahead. The replay window is one beacon wide: a broadcast ESP-NOW frame is sent once, never
retried, and one anchor's beacons reach the node in order, so a counter at or below the last accepted one
is a copy; a wider window would also take a delayed copy of a beacon the node missed.

Trust on first hearing: the node keeps no counter across its own resets, so the first beacons it hears
from an anchor could be replays. For PROBATION_MS after it first verifies a beacon of an anchor it only
raises that anchor's counter to the highest it verifies and uses none; if the anchor itself is heard in
that time (25 beacons at 50 Hz), recorded copies, all older, are refused from then on.

Without a key every well-formed beacon is used, as before beacons were signed, and `authenticated` is
False (the node says so at boot).
"""

try:  # the host imports this file as magfuse.fw.beaconauth, the board as the top-level beaconauth
    from . import beacon, hmac256
except ImportError:
    import beacon
    import hmac256

PROBATION_MS = 500

# What a beacon can be counted as (counts() names each "beacon_" + kind).
KINDS = ("accepted", "unsigned", "forged", "replayed", "probation", "malformed")


class Gate:
    def __init__(self, site_key, ticks_diff):
        self.key = hmac256.Key(site_key) if site_key else None
        self.authenticated = self.key is not None
        self._diff = ticks_diff
        self._state = {}  # anchor id -> [boot, seq, tick first verified, still in probation]
        self.accepted = 0
        self.unsigned = 0  # a well-formed beacon without a tag, at a site with a key
        self.forged = 0  # a fresh counter and a wrong tag
        self.replayed = 0  # a counter not newer than the anchor's last accepted (or verified) one
        self.probation = 0  # verified, not used: the anchor's first PROBATION_MS after the node heard it
        self.malformed = 0  # not a version-2 magfuse beacon at all (a version-1 anchor's beacons count here)

    def accept(self, msg, tick):
        """The anchor id of the beacon msg received at tick, or None when it must not be used."""
        b = beacon.unpack(msg)
        if b is None:
            self.malformed += 1
            return None
        aid, boot, seq, signed = b
        if self.key is None:
            self.accepted += 1
            return aid
        if not signed:
            self.unsigned += 1
            return None
        st = self._state.get(aid)
        if st is not None and (boot < st[0] or (boot == st[0] and seq <= st[1])):
            self.replayed += 1
            return None
        if not hmac256.equal(
            self.key.tag(memoryview(msg)[: beacon.HEADER], beacon.TAG), msg[beacon.HEADER :]
        ):
            self.forged += 1
            return None
        if st is None:
            self._state[aid] = [boot, seq, tick, True]
            self.probation += 1
            return None
        st[0] = boot
        st[1] = seq
        if st[3]:
            if self._diff(tick, st[2]) < PROBATION_MS:
                self.probation += 1
                return None
            st[3] = False
        self.accepted += 1
        return aid

    def counts(self):
        """The counters as the node's STATUS reports them: "beacon_" + each of KINDS, and beacon_auth (1 at a
        site with a key, 0 without)."""
        return {
            "beacon_auth": 1 if self.authenticated else 0,
            "beacon_accepted": self.accepted,
            "beacon_unsigned": self.unsigned,
            "beacon_forged": self.forged,
            "beacon_replayed": self.replayed,
            "beacon_probation": self.probation,
            "beacon_malformed": self.malformed,
        }
