"""The hardware layer: the only firmware code that touches hardware.

`hal.esp32.Board` drives a real ESP32 (machine.I2C, espnow, network.WLAN, the USB REPL UART); `hal.sim.Board`
(never deployed to a board) is backed by the world simulator. Both offer the same small interface:

    board.ticks_ms(), board.ticks_diff(a, b), board.ticks_add(t, ms), board.sleep_ms(ms)
                                   ticks wrap at 2**30 ms: deadlines use ticks_add, never +
    board.mac                      6 bytes
    board.i2c                      a machine.I2C-like bus for the HMC5883L driver
    board.send_beacon(msg)         anchor: broadcast one ESP-NOW beacon
    board.recv_beacon(timeout_ms)  mobile: (msg, rssi_dbm, arrival tick) of the oldest ESP-NOW message
                                   received and not yet read (the receive ring drops new ones when full),
                                   or None after timeout_ms
    board.drain_beacons()          mobile: drop what the receive ring holds; returns how many
    board.scan_aps()               mobile: [(bssid, channel, rssi)] of one Wi-Fi scan of the building's
                                   access points; blocks for the scan, ESP-NOW hears nothing meanwhile
    board.link                     the serial link to the host: read() -> bytes-like, write(buf), wait(ms)
    board.feed()                   feed the watchdog (the main loop, once a turn): a board not fed for
                                   WATCHDOG_MS resets
    board.release()                leaving for the REPL: Ctrl-C works again, the watchdog is not the
                                   firmware's to feed any more
    board.reset_cause()            why this boot: "power", "watchdog", "reset" (and "soft", "deepsleep")
"""

WATCHDOG_MS = 10000  # machine.WDT timeout: the longest the main loop may go without a turn
