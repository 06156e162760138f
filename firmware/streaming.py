"""Streaming mode of the mobile node: every raw sample, batched, while the robot drives (docs/protocol.md,
"Streaming").

STREAM with a period starts it: the node drops what the ESP-NOW ring holds, then reads every beacon the
radio hands it (signed, fresh and right at a site with a key: beaconauth) with the tick at which the radio
received it, and every magnetometer reading with the tick at which it was read, into a batch
(wirestream.Batch, one buffer allocated once). A batch goes out as one STREAM frame every period_ms, or
sooner when it is full. STREAM 0 sends the last batch, then the ACK, and the node is idle again.

The node counts what it cannot put in a batch: `missed` in each STREAM is the number of beacons of the
accepted anchors whose counters were skipped since the stream began (not heard, or lost in a full ESP-NOW
ring: the node cannot tell which), and STATUS gets `stream_batches`, `stream_missed`.
"""

import wire
import wirestream

_READ_MS = 2  # how long one turn waits for a beacon: short, so the magnetometer's 75 Hz is kept up with


class Streamer:
    def __init__(self, node):
        self.node = node
        self.period = 0
        self.batch = wirestream.Batch()
        self.seq = 0  # batches sent since the stream began
        self.missed = 0
        self.last = {}  # anchor id -> (boot, seq) of its last accepted beacon
        self.due = 0

    def active(self):
        return self.period > 0

    def command(self, seq, data):
        """STREAM: start (or change the period of) the stream, or stop it; one ACK or ERROR."""
        node = self.node
        try:
            period = wirestream.unpack_command(data)["period_ms"]
        except ValueError as e:
            return node.error(seq, wire.BAD_ARGUMENT, "STREAM refused: " + str(e))
        if period and node.pos.active():
            return node.error(
                seq, wire.BUSY, "STREAM refused: the node is positioning (POSITION_MODE 0 first)"
            )
        board = node.board
        if not period:
            if self.period:
                self.flush()
            self.period = 0
            return node.ack(seq)
        if not self.period:
            node.drain_beacons()  # what the ring holds was heard before the stream
            self.seq = 0
            self.missed = 0
            self.last = {}
            self._start(board.ticks_ms())
        self.period = period
        self.due = board.ticks_add(board.ticks_ms(), period)
        node.ack(seq)

    def _start(self, t0):
        mag = self.node.mag
        self.batch.start(self.seq, t0, self.missed, mag.gain if mag is not None else 0)

    def _count(self, aid, msg):
        import beacon

        b = beacon.unpack(msg)
        if b is None:
            return
        prev = self.last.get(aid)
        if prev is not None and prev[0] == b[0] and b[2] > prev[1] + 1:
            self.missed += b[2] - prev[1] - 1
        self.last[aid] = (b[0], b[2])

    def tick(self):
        """Read what the radio and the sensor have; send the batch when it is due or full."""
        node, board = self.node, self.node.board
        b = self.batch
        r = node.mag_poll()
        if r is not None:
            self._add_mag(board.ticks_ms(), r)
        got = node.recv_beacon(_READ_MS)
        if got is not None:
            aid = node.gate.accept(got[0], got[2])
            if aid is not None and aid in node.cfg["anchors"]:  # as SAMPLE: the anchors it expects
                self._count(aid, got[0])
                dt = board.ticks_diff(got[2], b.t0)
                if b.full() or not -wirestream.DT_LIMIT <= dt <= wirestream.DT_LIMIT:
                    self.flush()
                    dt = board.ticks_diff(got[2], b.t0)
                b.add_rssi(dt, aid, got[1])
        now = board.ticks_ms()
        if b.full() or board.ticks_diff(now, self.due) >= 0:
            self.due = board.ticks_add(self.due, self.period)
            if board.ticks_diff(now, self.due) > 0:
                self.due = board.ticks_add(now, self.period)  # fell a whole period behind: no burst
            self.flush()

    def _add_mag(self, tick, raw):
        b = self.batch
        dt = self.node.board.ticks_diff(tick, b.t0)
        if b.full() or not -wirestream.DT_LIMIT <= dt <= wirestream.DT_LIMIT:
            self.flush()
            dt = self.node.board.ticks_diff(tick, b.t0)
        b.add_mag(dt, raw)

    def flush(self):
        """Send the batch (an empty one too: the host sees the stream is alive) and start the next."""
        node = self.node
        node.send(wire.STREAM, self.batch.payload(self.missed))
        node.health.count("stream_batches")
        node.health.counters["stream_missed"] = self.missed
        self.seq += 1
        self._start(node.board.ticks_ms())
