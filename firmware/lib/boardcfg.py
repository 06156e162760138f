"""Board configuration: `board.json` at the root of a board's filesystem, written at deploy (schema 1).

    import boardcfg                        # on the host: from magfuse.fw import boardcfg
    cfg = boardcfg.load()                  # "board.json" in the cwd, which is "/" on a booted ESP32
    cfg["role"], cfg["id"], cfg["i2c"]["scl"]

`load` (and `loads`, `validate`) merge the defaults into what the file gives, one level deep for the
nested tables, and raise ValueError naming the key for an unknown key or a bad value. Only `schema`,
`role` and `id` are required. `dumps` writes a complete configuration in a fixed key order, identical
under CPython and MicroPython (whose dicts are unordered). docs/board-config.md describes every key.

Runs on MicroPython and CPython alike: no typing, no dataclasses, plain dicts.
"""

import json
from binascii import unhexlify

try:
    from micropython import const  # pyright: ignore[reportAssignmentType]
except ImportError:  # CPython

    def const(x):
        return x


SCHEMA = const(1)
PATH = "board.json"  # relative: "/" on the board after boot; the unix port's cwd stands in for it
ROLES = ("anchor", "mobile")
HALS = ("esp32", "sim")

# The keys in file order; `schema`, `role` and `id` have no default.
KEYS = (
    "schema",
    "role",
    "id",
    "hal",
    "channel",
    "tx_power_dbm",
    "beacon_hz",
    "samples",
    "anchor_timeout_ms",
    "anchors",
    "i2c",
    "mag_gain",
    "uart",
    "robot_uart",
    "site_key",
)
REQUIRED = ("schema", "role", "id")
# The beacons' HMAC-SHA256 key (beacon.py): at least 128 bits, at most SHA-256's 64-byte block.
KEY_MIN_BYTES = const(16)
KEY_MAX_BYTES = const(64)
_TABLE_KEYS = {
    "i2c": ("id", "scl", "sda", "freq"),
    "uart": ("id", "baud"),
    "robot_uart": ("id", "tx", "rx", "baud"),
}

# ESP32 (classic) GPIOs that exist and are free: 6..11 drive the SPI flash, 1 and 3 are UART0, the USB
# REPL; 34..39 are input-only, so they may be an RX pin but not SCL, SDA (open-drain outputs) or TX.
_OUT_PINS = (0, 2, 4, 5, 12, 13, 14, 15, 16, 17, 18, 19, 21, 22, 23, 25, 26, 27, 32, 33)
_IN_PINS = _OUT_PINS + (34, 35, 36, 37, 38, 39)
_OUT_WHAT = "an ESP32 GPIO free for output (not 1, 3, 6..11, 20, 24, 28..31 or the input-only 34..39)"
_IN_WHAT = "a free ESP32 GPIO (not 1, 3, 6..11, 20, 24, 28..31, above 39)"


def defaults():
    """A fresh dict of every optional key with its default value."""
    return {
        "hal": "esp32",
        "channel": 1,
        "tx_power_dbm": 19.5,
        "beacon_hz": 50,
        "samples": 10,
        "anchor_timeout_ms": 1500,
        "anchors": [1, 2, 3, 4, 5],
        "i2c": {"id": 0, "scl": 22, "sda": 21, "freq": 400000},
        "mag_gain": 1,
        "uart": {"id": 0, "baud": 115200},
        "robot_uart": {"id": 2, "tx": 17, "rx": 16, "baud": 115200},
        "site_key": None,
    }


def _shown(value):
    try:
        return json.dumps(value)
    except (TypeError, ValueError):
        return repr(value)


def _bad(key, what, value):
    raise ValueError(f"'{key}' must be {what}, got {_shown(value)}")


def _is_int(v):
    return isinstance(v, int) and not isinstance(v, bool)


def _int(key, v, lo, hi):
    if not _is_int(v) or not lo <= v <= hi:
        _bad(key, f"an integer {lo}..{hi}", v)


def _number(key, v, lo, hi, what):
    if not (_is_int(v) or isinstance(v, float)) or not lo <= v <= hi:
        _bad(key, what, v)


def _pin(key, v, pins, what):
    if not _is_int(v) or v not in pins:
        _bad(key, what, v)


def _table(key, given, default):
    if not isinstance(given, dict):
        _bad(key, "an object with keys " + ", ".join(_TABLE_KEYS[key]), given)
    out = dict(default)
    for k in given:
        if k not in _TABLE_KEYS[key]:
            raise ValueError(f"unknown key '{key}.{k}'")
        out[k] = given[k]
    return out


def validate(raw):
    """The complete configuration for `raw` (a dict from board.json): defaults merged, every value checked."""
    if not isinstance(raw, dict):
        raise ValueError(f"the configuration must be a JSON object, got {_shown(raw)}")
    for k in raw:
        if k not in KEYS:
            raise ValueError(f"unknown key '{k}'")
    for k in REQUIRED:
        if k not in raw:
            raise ValueError(f"missing key '{k}'")
    cfg = defaults()
    for k in raw:
        cfg[k] = _table(k, raw[k], cfg[k]) if k in _TABLE_KEYS else raw[k]

    if not _is_int(cfg["schema"]) or cfg["schema"] != SCHEMA:
        _bad("schema", f"{SCHEMA} (this firmware reads schema {SCHEMA} only)", cfg["schema"])
    if cfg["role"] not in ROLES:
        _bad("role", " or ".join(f'"{r}"' for r in ROLES), cfg["role"])
    _int("id", cfg["id"], 1, 254)
    if cfg["hal"] not in HALS:
        _bad("hal", " or ".join(f'"{h}"' for h in HALS), cfg["hal"])
    _int("channel", cfg["channel"], 1, 13)
    # ESP-IDF's esp_wifi_set_max_tx_power takes 2..20 dBm (in 0.25 dB steps).
    _number("tx_power_dbm", cfg["tx_power_dbm"], 2, 20, "a number of dBm 2..20")
    # 200 Hz from each of up to 20 anchors is already half the airtime of 1 Mbit/s ESP-NOW frames.
    _number("beacon_hz", cfg["beacon_hz"], 0.1, 200, "a number of Hz 0.1..200")
    _int("samples", cfg["samples"], 1, 100)
    _int("anchor_timeout_ms", cfg["anchor_timeout_ms"], 100, 60000)
    anchors = cfg["anchors"]
    if not isinstance(anchors, list) or not 1 <= len(anchors) <= 20:
        _bad("anchors", "a list of 1..20 anchor ids", anchors)
    for a in anchors:
        if not _is_int(a) or not 1 <= a <= 254 or anchors.count(a) > 1:
            _bad("anchors", "a list of distinct anchor ids 1..254", anchors)
    _int("mag_gain", cfg["mag_gain"], 0, 7)  # HMC5883L CRB GN2..GN0; 1 is the datasheet default 1.3 Ga

    i2c = cfg["i2c"]
    _int("i2c.id", i2c["id"], 0, 1)
    _pin("i2c.scl", i2c["scl"], _OUT_PINS, _OUT_WHAT)
    _pin("i2c.sda", i2c["sda"], _OUT_PINS, _OUT_WHAT)
    _int("i2c.freq", i2c["freq"], 10000, 400000)  # the HMC5883L is specified up to 400 kHz fast mode
    uart = cfg["uart"]
    _int("uart.id", uart["id"], 0, 2)
    _int("uart.baud", uart["baud"], 300, 5000000)
    robot = cfg["robot_uart"]
    _int("robot_uart.id", robot["id"], 1, 2)
    if robot["id"] == uart["id"]:
        _bad("robot_uart.id", "a UART other than uart.id", robot["id"])
    _pin("robot_uart.tx", robot["tx"], _OUT_PINS, _OUT_WHAT)
    _pin("robot_uart.rx", robot["rx"], _IN_PINS, _IN_WHAT)
    _int("robot_uart.baud", robot["baud"], 300, 5000000)
    used = {}
    for key, pin in (
        ("i2c.scl", i2c["scl"]),
        ("i2c.sda", i2c["sda"]),
        ("robot_uart.tx", robot["tx"]),
        ("robot_uart.rx", robot["rx"]),
    ):
        if pin in used:
            _bad(key, "a GPIO not already used by " + used[pin], pin)
        used[pin] = key
    key = cfg["site_key"]
    if key is not None and not _is_hex_key(key):  # the value is not echoed: it may be most of a secret
        what = "a string of " + str(len(key)) + " characters" if isinstance(key, str) else type(key).__name__
        raise ValueError("'site_key' must be " + _KEY_WHAT + ", got " + what)
    return cfg


_KEY_WHAT = f"null or a key of {KEY_MIN_BYTES}..{KEY_MAX_BYTES} bytes as hex digits (an even count)"


def _is_hex_key(v):
    if not isinstance(v, str) or len(v) % 2 or not 2 * KEY_MIN_BYTES <= len(v) <= 2 * KEY_MAX_BYTES:
        return False
    for ch in v:
        if ch not in "0123456789abcdefABCDEF":
            return False
    return True


def site_key(cfg):
    """The site key of a validated configuration as bytes, or None at a site without one (unsigned beacons)."""
    key = cfg.get("site_key")
    return None if key is None else unhexlify(key)


def loads(text):
    """The validated configuration in JSON text."""
    try:
        raw = json.loads(text)
    except ValueError as exc:
        raise ValueError(f"not valid JSON ({exc})") from None
    return validate(raw)


def load(path=PATH):
    """The validated configuration in the file `path`; OSError if it is missing."""
    with open(path) as f:
        text = f.read()
    try:
        return loads(text)
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None


def _json(value, keys=()):
    if isinstance(value, dict):  # only the tables, whose key order `keys` gives
        return "{" + ", ".join(json.dumps(k) + ": " + _json(value[k]) for k in keys) + "}"
    if isinstance(value, list):
        return "[" + ", ".join(_json(v) for v in value) + "]"
    return json.dumps(value)


def dumps(cfg):
    """`cfg` validated and completed, as board.json text: one key a line, in KEYS order."""
    cfg = validate(cfg)
    lines = [f'  "{k}": {_json(cfg[k], _TABLE_KEYS.get(k, ()))}' for k in KEYS]
    return "{\n" + ",\n".join(lines) + "\n}\n"
