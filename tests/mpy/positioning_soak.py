# Positioning for a long while on the simulated board (run from the compiled firmware tree, in a folder
# holding board.json and model.mfq, against a world server): prints the heap after gc.collect() every
# `every` fixes, then the fix count. Usage: micropython positioning_soak.py FIXES EVERY RATE_DHZ
import gc
import sys

import boardcfg

cfg = boardcfg.load("board.json")
del sys.modules["boardcfg"]  # as main.config() lets it go once board.json is read
del boardcfg
import mobile  # noqa: E402
from hal import sim as hal  # noqa: E402


class _Sink:
    def write(self, buf):
        return len(buf)


fixes, every, rate = int(sys.argv[-3]), int(sys.argv[-2]), int(sys.argv[-1])
board = hal.Board(cfg)
node = mobile.Mobile(board, cfg)
if node.pos.model is None:
    print("no model:", node.pos.model_error)
    sys.exit(1)
node.out.stream = _Sink()  # the frames go nowhere: this harness prints its own figures
node.pos.mode(0, rate, False)
heaps = [0] * (fixes // every)  # allocated before: a list that grew here would be counted
k = 0
while node.pos.seq < fixes:
    node.pos.tick()
    board.feed()  # as the main loop does: the watchdog resets a node that stops feeding it
    if node.pos.seq == (k + 1) * every:
        gc.collect()
        heaps[k] = gc.mem_alloc()
        k += 1
print("heap", " ".join(str(h) for h in heaps))
print("fixes", node.pos.seq, "free", gc.mem_free())
