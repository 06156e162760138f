# Constructs the ESP32 hardware layer against stand-ins and checks what it asked of them (unix port).
import beacon
import boardcfg
import machine
from hal import esp32

cfg = boardcfg.validate({"schema": 1, "role": "anchor", "id": 3, "hal": "esp32"})
b = esp32.Board(cfg)
assert b.sta.cfg["channel"] == 1 and b.sta.cfg["txpower"] == 19.5, b.sta.cfg
assert b.now.peers == [b"\xff" * 6]
b.send_beacon(beacon.pack(3, 1, 7))
assert b.now.sent[0][1] == beacon.pack(3, 1, 7)
msg, rssi, t = b.recv_beacon(10)
assert beacon.unpack(msg) == (3, 1, 7, False) and rssi == -61 and t == 1234
assert b.drain_beacons() == 0
assert ("I2C", 0, 400000) in machine.calls
assert ("UART", 2, 115200, 17, 16) in machine.calls  # the robot's UART for $MFPOS lines
assert ("WDT", 10000) in machine.calls and b.reset_cause() == "watchdog"
b.feed()
assert b.wdt.fed == 1
b.release()  # the REPL: a timer feeds the watchdog from now on
assert ("Timer", 2500, machine.Timer.PERIODIC) in machine.calls
b._timer.callback(b._timer)
assert b.wdt.fed == 2
print("esp32 hal ok")
