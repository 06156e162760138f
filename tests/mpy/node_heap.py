# Where a mobile node's heap goes beside its model, phase by phase, on the 32-bit unix port from the
# compiled firmware tree, in a folder holding board.json, upload.mfq (the model) and big.mfq (one the heap
# cannot hold), against a world server (MAGFUSE_SIM). The node boots without a model; then, as the host's
# commands would come: the model uploaded (MODEL_BEGIN, MODEL_CHUNKs, MODEL_COMMIT), POSITION_MODE with the
# filter and FIXES fixes (the robot's SET_ODOMETRY after each), POSITION_MODE 0, big.mfq uploaded (refused),
# POSITION_MODE with the filter and FIXES fixes again, POSITION_MODE 0.
#     micropython -X heapsize=... node_heap.py FIXES
# Each phase prints `phase NAME ALLOC FREE FLASH_ERRORS ANSWER` (heap allocated and free after gc.collect(),
# the flash_errors counter: the positioning settings not kept, and the command's ACK or ERROR text) and
# micropython.mem_info()'s lines ('max free sz': the longest free run, in 16-byte blocks); a run of fixes
# also `heaps NAME H1 H2 H3 H4`, the heap allocated after each quarter of them.
import gc
import struct
import sys
from binascii import crc32

import boardcfg

cfg = boardcfg.load("board.json")
del sys.modules["boardcfg"]  # as main.config() lets it go once board.json is read
del boardcfg
import micropython  # noqa: E402
import mobile  # noqa: E402
import wirepos  # noqa: E402
from hal import sim as hal  # noqa: E402


class _Sink:
    """The node's frames go nowhere; the answer to the last command (ACK, or the ERROR's text) is kept."""

    answer = None

    def write(self, buf):
        return len(buf)


fixes = int(sys.argv[-1])
board = hal.Board(cfg)
node = mobile.Mobile(board, cfg)
sink = _Sink()
node.out.stream = sink
_ack, _error = node.ack, node.error
heaps = [0] * 4  # allocated before: a list that grew here would be counted


def ack(seq):
    sink.answer = "ACK"
    _ack(seq)


def error(seq, code, text):
    sink.answer = "ERROR " + text
    _error(seq, code, text)


node.ack, node.error = ack, error


def report(name):
    gc.collect()
    flash = node.health.counters.get("flash_errors", 0)
    print("phase", name, gc.mem_alloc(), gc.mem_free(), flash, sink.answer)
    micropython.mem_info()
    sink.answer = None


def command(cmd, data):
    node._answered = False
    node.pos.command(0, cmd, data)


def mode(rate_dhz, filt):
    flags = wirepos.MODE_TEXT | (wirepos.MODE_FILTER if filt else 0)
    command(wirepos.CMD_POSITION_MODE, struct.pack("<HB", rate_dhz, flags))


def upload(path):
    """The file at path as the host uploads it: its size and CRC, then 200-byte chunks, then the commit."""
    crc = size = 0
    with open(path, "rb") as f:
        while True:
            b = f.read(200)
            if not b:
                break
            crc = crc32(b, crc)
            size += len(b)
    command(wirepos.CMD_MODEL_BEGIN, struct.pack("<II", size, crc))
    with open(path, "rb") as f:
        for o in range(0, size, 200):
            command(wirepos.CMD_MODEL_CHUNK, struct.pack("<I", o) + f.read(200))
    command(wirepos.CMD_MODEL_COMMIT, b"")


odo = struct.pack("<hhhH", 20, -10, 0, 0)  # 2 cm east, 1 cm south, no turn, fresh


def run(name):
    """fixes fixes at the mode's rate, the main loop's turns, with an odometry after each; the heap after
    each quarter."""
    s = node.pos.seq
    for k in range(4):
        while node.pos.active() and node.pos.seq < s + (k + 1) * fixes // 4:
            seq = node.pos.seq
            node.pos.tick()
            board.feed()
            if node.pos.seq != seq:
                command(wirepos.CMD_SET_ODOMETRY, odo)
        gc.collect()
        heaps[k] = gc.mem_alloc()
    print("heaps", name, heaps[0], heaps[1], heaps[2], heaps[3], "fixes", node.pos.seq - s)
    report(name)


report("boot")
upload("upload.mfq")
report("uploaded")
mode(500, True)
report("filter_on")
run("fixes")
mode(0, False)
report("off")
upload("big.mfq")
report("refused")
mode(500, True)
report("filter_again")
run("fixes_again")
mode(0, False)
report("off_again")
