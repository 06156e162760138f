# The heap the node's tracking filter takes beside its model: the code of track.py and the model's filter
# module, then the filter's state (track.Tracker.prepare), on the 32-bit unix port from the compiled tree.
#     MICROPYPATH=<compiled>/lib micropython -X heapsize=... tests/mpy/filter_heap.py model.mfq
import gc
import sys

import mlpq
import mlpq_fast
import wirepos  # noqa: F401 - the node has it loaded (positioning): not the filter's

m = mlpq.load(sys.argv[1], mlpq_fast.FastModel)
gc.collect()
a0 = gc.mem_alloc()
import track  # noqa: E402

if m.head == mlpq.HEAD_CELLS:
    import trackgrid  # noqa: F401
else:
    import trackkf  # noqa: F401
gc.collect()
a1 = gc.mem_alloc()
t = track.Tracker()
why = t.prepare(m)
gc.collect()
print("code", a1 - a0, "state", gc.mem_alloc() - a1, "why", why)
