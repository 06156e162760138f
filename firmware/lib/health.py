"""A node's health: the counters a STATUS reply carries, and what it says about a fault (docs/hardware.md).

    h = health.Health(store="counters.json")   # boots and watchdog resets survive a reset in that file
    h.boot("watchdog")                          # once at start: counts the boot (and why), writes the file
    h.count("i2c_errors")                        # any counter, created at its first count
    text = h.fault(e)                            # counts exc_<class>, returns "OSError: [Errno 5] EIO"
    if h.should_log(now_ms, ticks_diff, text):   # at most one LOG a second, and never twice the same line
        ...                                      # a second running
    h.counters                                   # {name: int}: what STATUS serialises (wire.pack_status)

Any module of the node may keep its own counters in the same dict (`node.health.count("beacons_replayed")`):
STATUS reports every name it holds. Names are 1..24 of a-z 0-9 _ (wire.MAX_COUNTER_NAME), at most
wire.MAX_COUNTERS of them; exception kinds beyond the room left are counted as exc_other.
"""

import json
import os

_PERSISTENT = ("boots", "resets_watchdog")  # the counters kept across a reset
_EXC_ROOM = 40  # exception kinds are given their own counter while the dict holds fewer names than this
_LOG_GAP_MS = 1000  # one fault LOG a second at most (a fault that repeats in a loop must not flood the link)
_COUNT_MAX = 4294967295  # a u32 on the wire: a counter saturates there


class Health:
    def __init__(self, store=None):
        self.store = store
        self.counters = {}
        self.note = ""
        self._last_log = None
        self._last_text = None

    def count(self, name, k=1):
        v = self.counters.get(name, 0) + k
        self.counters[name] = v if v < _COUNT_MAX else _COUNT_MAX

    def fault(self, e):
        """Count an exception by its class; returns 'Class: message' for a LOG line."""
        cls = type(e).__name__
        name = "exc_" + cls.lower()
        ok = len(name) <= 24
        for ch in name:
            if not ("a" <= ch <= "z" or "0" <= ch <= "9" or ch == "_"):
                ok = False
        if not ok or (name not in self.counters and len(self.counters) >= _EXC_ROOM):
            name = "exc_other"
        self.count(name)
        return cls + ": " + str(e)

    def should_log(self, now, ticks_diff, text):
        """True when a fault LOG may go out now: not within a second of the last, unless the text differs."""
        if self._last_log is not None and text == self._last_text:
            if ticks_diff(now, self._last_log) < _LOG_GAP_MS:
                return False
        self._last_log = now
        self._last_text = text
        return True

    def boot(self, cause):
        """Count this boot (and a watchdog reset) in the counters kept across resets; writes the store."""
        if self.store is not None:
            try:
                with open(self.store) as f:
                    kept = json.loads(f.read())
                for k in _PERSISTENT:
                    v = kept.get(k)
                    if type(v) is int and 0 <= v < _COUNT_MAX:
                        self.counters[k] = v
            except (OSError, ValueError, AttributeError):
                pass  # none yet, or damaged: counting starts again
        self.count("boots")
        if cause == "watchdog":
            self.count("resets_watchdog")
        self.save()

    def save(self):
        if self.store is None:
            return
        kept = {}
        for k in _PERSISTENT:
            kept[k] = self.counters.get(k, 0)
        tmp = self.store + ".new"
        try:
            with open(tmp, "w") as f:
                f.write(json.dumps(kept))
            try:
                os.rename(tmp, self.store)
            except OSError:
                os.remove(self.store)
                os.rename(tmp, self.store)
        except OSError:
            self.count("flash_errors")

    def status(self):
        """The STATUS message dict."""
        return {"counters": self.counters, "note": self.note}
