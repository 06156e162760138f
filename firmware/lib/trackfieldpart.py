"""A version-10 artifact's field-map part (docs/model-format.md): its reading (mlpq's loader) and its checks
(mlpqcheck.validate's), in a module of their own that the node loads with such a model and lets go with
the checks (mlpq.validate): the filter (trackfield.py) holds none of this code.

    spec = trackfieldpart.read_part(r, nx, ny, n_free)    # mlpq's reader r at the part
    trackfieldpart.check(model)                           # ValueError, one sentence
"""

try:  # the host imports this file as magfuse.fw.trackfieldpart
    from .mlpq import HEAD_POSITION
    from .trackfield import SIDE_MAX, SQUARES_MAX
except ImportError:
    from mlpq import HEAD_POSITION
    from trackfield import SIDE_MAX, SQUARES_MAX

VERSION = 10  # the artifact version with the field map's part (mlpq reads it)
PART_BYTES = 44  # the part's fixed fields (h_mm ... field_temperature), before its mask and map


def read_part(r, nx, ny, n_free):
    """A version-10 artifact's field-map part from mlpq's reader r (the lattice's nx, ny and free squares'
    count from its header): the filter's spec. ValueError where the mask does not hold n_free squares."""
    h, ox, oy, o0, o1, o2, s0, s1, s2, g0, g1, g2, ft = r.take("<HiiiiiHHHffff")
    n = nx * ny
    mask = bytes(r.take("<" + str((n + 7) >> 3) + "s")[0])
    k = 0
    for i in range(len(mask) << 3):
        if (mask[i >> 3] >> (i & 7)) & 1:
            if i >= n:
                k = -1
                break
            k += 1
    if k != n_free or not n_free:
        raise ValueError("model artifact has a field map whose free squares are not its header's")
    return (h, ox, oy, nx, ny, mask, r.array("b", 3 * n_free), (o0, o1, o2), (s0, s1, s2), (g0, g1, g2), ft)


def check(m):
    """mlpqcheck.validate's checks of a version-10 artifact's field map (mlpq.Model.track[11], the spec):
    ValueError, one sentence, unless it is the position head's, on a lattice the filter takes (SIDE_MAX,
    SQUARES_MAX), its values within the small integers and floats its step assumes. Here, not in
    mlpqcheck: a node loads this code for such a model only (mlpqcheck's at every model's load)."""
    f = m.track[11]
    if m.head != HEAD_POSITION:
        raise ValueError(
            "model artifact has a field map for a cells model (the position head's filter takes it)"
        )
    h, ox, oy, nx, ny = f[0], f[1], f[2], f[3], f[4]
    if not (1 <= nx <= SIDE_MAX and 1 <= ny <= SIDE_MAX and nx * ny <= SQUARES_MAX):
        raise ValueError(
            "model artifact has a field map of "
            + str(nx)
            + " x "
            + str(ny)
            + " squares (at most 64 a side, 2560 in all)"
        )
    lim = 1 << 29
    if not (10 <= h <= 10000 and -lim < ox < lim and -lim < oy < lim):
        raise ValueError(
            "model artifact has a field map's lattice out of range (squares of 10 mm .. 10 m, origin within 500 km)"
        )
    for k in range(3):
        if not (-lim < f[7][k] < lim and f[8][k] >= 1 and 0.001 <= f[9][k] <= 1000.0):
            raise ValueError("model artifact has a field map's offset, scale or sigma out of range")
    if not (0.0 <= f[10] <= 4.0):
        raise ValueError("model artifact has a field map's temperature out of range (0 .. 4)")
