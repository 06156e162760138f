"""The host checks every FINGERPRINT's statistics against its raw samples, with the firmware's own rule.

A FINGERPRINT carries each anchor's RSSI samples and the raw magnetometer counts next to the statistics the
node computed from them (sampling.rssi_stats, sampling.mag_stats). A CRC says the bytes arrived as sent, not
that the statistics are those of the samples: magfuse.records recomputes them and refuses a contradiction,
and the collector counts and skips it as a corrupt frame, saying why in its summary; a re-run takes the
point again. The end-to-end test puts a tampering relay between the collector and a simulated node running
the firmware: it re-encodes chosen FINGERPRINTs with one statistic changed and a valid CRC.
"""

from __future__ import annotations

import os
import select
import threading
import tty

import pytest

from magfuse.collect import collect
from magfuse.fw import sampling, wire
from magfuse.fw.hmc5883l import OVERFLOW
from magfuse.records import Contradiction, contradiction, from_fingerprint
from magfuse.store import Store

RAW = [(100, -200, 50), (104, -198, 47), (99, -203, 52), (101, -201, 49)]


def node_fingerprint(seq=3, calibrated=False) -> dict:
    """A FINGERPRINT as a node builds it (sampling's records), decoded from its frame as the host gets it."""
    cal = sampling.calibration([1.0, 0, 0, 0, 1.0, 0, 0, 0, 1.0], [14.0, -9.5, 6.0]) if calibrated else None
    fp = {
        "point_seq": seq,
        "t_ms": 812,
        "anchors": [
            sampling.anchor_record(1, [-61, -62, -61, -60, -63]),
            sampling.anchor_record(2, []),
            sampling.anchor_record(3, [-80]),
        ],
        "mag": sampling.mag_record([*RAW, (OVERFLOW, 0, 0)], 1, cal),
    }
    return _through_wire(fp)


def _through_wire(fp: dict) -> dict:
    """fp encoded as a CRC-valid frame and decoded again: what the host gets."""
    return wire.decode(wire.encode(wire.FINGERPRINT, 9, fp)[:-1])[2]


def _changed(fp: dict, change) -> dict:
    """fp with one change, through a CRC-valid frame and back (what a board or a line could deliver)."""
    fp = _through_wire(fp)
    change(fp)
    return _through_wire(fp)


def test_a_nodes_fingerprints_pass_calibrated_or_not():
    for cal in (False, True):
        fp = node_fingerprint(calibrated=cal)
        assert contradiction(fp) is None
        rec = from_fingerprint(fp, 3, "grid", 1.0, 2.0)
        assert rec.rssi[0].mean_dbm == -61.4 and rec.mag is not None and rec.mag.n_valid == 4


def _anchor(i, **kw):
    return lambda fp: fp["anchors"][i].update(kw)


def _mag(**kw):
    return lambda fp: fp["mag"].update(kw)


CONTRADICTIONS = [  # (name, change, fragment of the sentence)
    ("rssi-mean", _anchor(0, mean_ddbm=-613), "anchor 1 reports n, mean and spread (5, -613, 11)"),
    ("rssi-spread", _anchor(0, spread_ddb=0), "anchor 1"),
    ("rssi-single-sample-spread", _anchor(2, spread_ddb=5), "anchor 3"),
    ("rssi-unheard-with-samples", _anchor(1, n=2, samples=[-70, -71], mean_ddbm=-700, spread_ddb=7), "anchor 2"),
    ("mag-mean", lambda fp: fp["mag"].update(mean_nt=(fp["mag"]["mean_nt"][0] + 1, *fp["mag"]["mean_nt"][1:])), "mean and spread"),
    ("mag-spread", _mag(spread_nt=(0, 0, 0)), "mean and spread"),
    ("mag-valid-count", _mag(n=5), "reports 5 valid samples"),
    ("mag-overflow-flag", _mag(overflow=False), "overflow False"),
    ("mag-world-frame-uncalibrated", _mag(world_frame=True), "plan's frame but not as calibrated"),
]  # fmt: skip


@pytest.mark.parametrize(("name", "change", "fragment"), CONTRADICTIONS, ids=[c[0] for c in CONTRADICTIONS])
def test_a_contradiction_is_refused_with_one_sentence(name, change, fragment):
    fp = _changed(node_fingerprint(), change)
    why = contradiction(fp)
    assert why is not None and fragment in why and "\n" not in why, why
    with pytest.raises(Contradiction, match="FINGERPRINT of point 3: "):
        from_fingerprint(fp, 3, "grid", 1.0, 2.0)


def test_a_calibrated_field_is_held_to_its_count_and_overflow_only():
    """Its mean and spread come from the node's calibration, which the message does not carry."""
    fp = _changed(node_fingerprint(calibrated=True), _mag(spread_nt=(1, 2, 3)))
    assert contradiction(fp) is None
    fp = _changed(node_fingerprint(calibrated=True), _mag(n=3))
    assert "reports 3 valid samples" in (contradiction(fp) or "")


class TamperingRelay:
    """A pty between the host and a board that re-encodes the FINGERPRINTs of chosen points with one
    anchor's mean off by 0.1 dB, a valid CRC on them; every other frame goes through unchanged."""

    def __init__(self, board_port: str, tamper: set[int]):
        self.tamper = tamper
        self.tampered = 0
        self.board = os.open(board_port, os.O_RDWR | os.O_NOCTTY)
        tty.setraw(self.board)
        self.master, slave = os.openpty()
        tty.setraw(slave)
        self.port = os.ttyname(slave)
        self._slave = slave
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join(2)
        for fd in (self.board, self.master, self._slave):
            os.close(fd)

    def _run(self):
        deframer = wire.Deframer()
        while not self._stop.is_set():
            ready, _, _ = select.select([self.board, self.master], [], [], 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 4096)
                except OSError:
                    return
                if fd == self.master:
                    os.write(self.board, data)
                    continue
                for mtype, seq, msg in deframer.feed(data):
                    if mtype == wire.FINGERPRINT and msg["point_seq"] in self.tamper:
                        heard = next(a for a in msg["anchors"] if a["n"])
                        heard["mean_ddbm"] += 1
                        self.tampered += 1
                    os.write(self.master, wire.encode(mtype, seq, msg))


def test_collect_skips_and_counts_a_contradicting_fingerprint_and_a_rerun_takes_the_point(tmp_path):
    from magfuse.sim.boardsim import SimBoard

    plan = tmp_path / "plan.csv"
    plan.write_text("seq,kind,x,y\n0,grid,1.0,1.0\n1,grid,2.0,1.0\n2,grid,3.0,1.0\n3,test,2.0,2.0\n")
    db = tmp_path / "survey.sqlite"
    with SimBoard("room", seed=1) as board:
        with TamperingRelay(board.port, {1, 2}) as relay:
            s = collect(relay.port, plan, db, robot=board.robot_url, n=5, progress=False)
        assert relay.tampered == 2
        assert s.collected == 2 and len(s.contradictions) == 2
        line = s.line()
        assert "2 FINGERPRINTs contradicting their own samples skipped" in line
        assert "FINGERPRINT of point 1: anchor" in line and "FINGERPRINT of point 2: anchor" in line
        with Store.open(db) as st:
            (survey,) = st.surveys()
            assert st.done_seqs(survey.id) == {0, 3}
        again = collect(board.port, plan, db, robot=board.robot_url, n=5, progress=False)
    assert again.collected == 2 and again.skipped == 2 and not again.contradictions
    with Store.open(db) as st:
        assert st.done_seqs(st.surveys()[0].id) == {0, 1, 2, 3}
