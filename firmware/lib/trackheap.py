"""The heap the node's tracking filter takes beside its model on a 32-bit board: the code of track.py and of
the model's filter module (.mpy), and the filter's state (docs/model-format.md, "Tracking").

    trackheap.filter_bytes(mlpq.HEAD_CELLS, 110, 15 * 10)   # the grid filter of 110 cells on a 15 x 10 lattice
    trackheap.of_model(mlpq.Model(data))                    # the same from an artifact's tracking section

A model that can filter must fit the board's model budget with its filter (magfuse.export.board_fit,
magfuse.learn.budget): POSITION_MODE may ask for it at any time. Host-only (magfuse.board.HOST_ONLY): the
node learns its heap by MemoryError. tests/test_filter_heap.py holds these figures to the 32-bit port.
"""

try:  # the host imports this file as magfuse.fw.trackheap
    from .mlpq import HEAD_CELLS
    from .mlpqsize import _arr
    from .trackgrid import subdivision
except ImportError:
    from mlpq import HEAD_CELLS
    from mlpqsize import _arr
    from trackgrid import subdivision

# track.py with trackgrid.py (and tracklattice.py, which it builds on), and with trackkf.py: the heap their import takes on the 32-bit unix port once
# the firmware has booted and loaded a model (tests/test_filter_heap.py; the interpreter's string pool
# grows in steps, which this includes).
GRID_CODE_BYTES = 9072
KALMAN_CODE_BYTES = 6992
# The grid filter's fixed state: its kernel (17 int32), its output (6 int32), the instance, its attribute
# table and the Tracker; the Kalman filter's state: the instance, its four int32 arrays and the Tracker.
GRID_FIXED_BYTES = 512
KALMAN_STATE_BYTES = 320
# The field filter (a version-10 model's, trackfield.FieldFilter): the code of track.py, tracklattice.py and
# trackfield.py imported together (as positioning does with such a model; measured apart, the sum comes out
# short, the string pool growing in between), and its fixed state: its kernel, out, m, cv, fw, flim
# (int32), the instance, its attribute table and the Tracker (the same 752 bytes on the room's and the
# vectors' lattices). Measured like the others (tests/test_filter_heap.py).
FIELD_CODE_BYTES = 11152
FIELD_FIXED_BYTES = 752
# trackcompass.py's code and its Compass (the instance, out and prev: 3 int32 each), made beside the filter
# when the artifact carries the compass's part (version 9; measured likewise).
COMPASS_CODE_BYTES = 1632
COMPASS_STATE_BYTES = 144


def filter_bytes(head, c, lattice_n, side=0):
    """Heap bytes of the filter of a model with this head and c outputs, whose cells lie on a lattice of
    lattice_n squares (nx * ny; 0: the cells head has no grid filter, which costs nothing), side its longer
    side max(nx, ny) in squares."""
    if head != HEAD_CELLS:
        return KALMAN_CODE_BYTES + KALMAN_STATE_BYTES
    if not lattice_n:
        return 0
    # trackgrid.GridFilter: the posterior (int16) per square of the fine lattice (each square split s x s),
    # one of its rows or columns (int32), each square's cell (int16), each cell's likelihood (u16)
    s = subdivision(lattice_n, 1)
    state = _arr("h", lattice_n * s * s) + _arr("i", side * s) + _arr("h", lattice_n) + _arr("H", c)
    return GRID_CODE_BYTES + GRID_FIXED_BYTES + state


def field_bytes(nx, ny, n_free):
    """Heap bytes of the position head's field-map filter (trackfield.FieldFilter) on an nx x ny lattice
    with n_free free squares: its code and that of track.py and tracklattice.py, which it builds on, its
    state (the posterior int16 per square, a row or column and each axis's exponents int32) and the map it
    reads (int8, three per free square, and the free squares' bit mask: the artifact's part, which the model
    holds)."""
    n = nx * ny
    state = _arr("h", n) + _arr("i", max(nx, ny)) + _arr("i", nx) + _arr("i", ny)
    return FIELD_CODE_BYTES + FIELD_FIXED_BYTES + state + _arr("b", 3 * n_free) + _arr("B", (n + 7) // 8)


def compass_bytes(has_compass):
    """Heap bytes of the compass (trackcompass.Compass and its code) a node makes beside its filter."""
    return COMPASS_CODE_BYTES + COMPASS_STATE_BYTES if has_compass else 0


def of_model(m):
    """filter_bytes of a parsed artifact (mlpq.Model), from its head and tracking section (field_bytes for
    one with the field map's part), and the compass's heap when the section has its part (a cells model
    without a grid has no filter, nor a compass)."""
    f = m.track[11]  # a version-10 artifact's field map: its filter in the Kalman filter's place
    if f is not None:
        n = field_bytes(f[3], f[4], len(f[6]) // 3)
    else:
        n = filter_bytes(m.head, m.c, m.track[7] * m.track[8], max(m.track[7], m.track[8]))
    return n + compass_bytes(m.track[10] is not None) if n else 0
