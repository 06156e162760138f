"""Import-test stand-in for the ESP32 `network` module (v1.29 API names only)."""


class WLAN:
    IF_STA = 0
    IF_AP = 1
    PM_NONE = 0

    def __init__(self, interface_id):
        self.cfg = {"mac": b"\x24\x0a\xc4\x00\x00\x01"}
        self.is_active = False

    def active(self, on=None):
        if on is not None:
            self.is_active = on
        return self.is_active

    def disconnect(self):
        pass

    def config(self, *args, **kwargs):
        if args:
            return self.cfg[args[0]]
        if not self.is_active:
            raise OSError("WLAN not active")
        self.cfg.update(kwargs)
