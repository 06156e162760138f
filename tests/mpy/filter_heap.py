# The heap the node's tracking filter takes beside its model: the code of track.py and the model's filter
# module, then the filter's state (track.Tracker.prepare), on the 32-bit unix port from the compiled tree;
# for an artifact with the compass's part then the code of trackcompass.py (sampling, which it imports, is
# loaded first: the node has it, locate's) and the Compass's state.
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
a2 = gc.mem_alloc()
if m.track[10] is not None:
    import sampling  # noqa: F401

    gc.collect()
    a3 = gc.mem_alloc()
    import trackcompass

    gc.collect()
    a4 = gc.mem_alloc()
    c = trackcompass.of_model(m)
    gc.collect()
    print("compass_code", a4 - a3, "compass_state", gc.mem_alloc() - a4)
print("code", a1 - a0, "state", a2 - a1, "why", why)
