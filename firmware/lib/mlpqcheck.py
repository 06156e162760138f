"""The int8 artifact's validation: what the board needs of a model beyond a well-formed file.

    mlpq.Model(data)                         # parses, then calls validate(model): ValueError, one sentence
    mlpqcheck.validate(model, boardprofile.get("esp32-generic"))   # the host adds the board's model budget

A CRC-valid artifact can still crash the node or make it report nonsense: an unknown feature set, anchors
listed twice, an input width that is not the feature set's for its anchors, a NaN or infinite float, a
tanh table beyond int16, weights whose sums leave the board's 32-bit accumulators, outputs beyond what a
POSITION frame carries. Every check here runs on the board and on the host alike (docs/model-format.md,
"Validation"); mlpq.Model calls validate() at the end of every parse, so the node refuses such a model at
MODEL_COMMIT and at boot, and `magfuse export` and `magfuse upload-model` refuse it before writing or
sending. Nothing here allocates more than a few integers.
"""

try:  # the host imports this file as magfuse.fw.mlpqcheck, the board as the top-level mlpqcheck
    from . import features, mlpq
except ImportError:
    import features
    import mlpq

ACC_MAX = 2147483647  # every accumulator within an int32 (the board's viper arithmetic is 32-bit)
FLOAT_MAX = 1e30  # scalings and offsets: a product with any input stays far inside float32 (3.4e38)
FLOOR_MIN_DBM = -200.0  # floor_dbm within [FLOOR_MIN_DBM, 0]
POSITION_MAX_M = 2147483  # |x|, |y| a POSITION frame carries (int32 millimetres)


_FLOAT_MIN = -FLOAT_MAX  # a constant: a negation in the loop would box a float per item on the board


def _floats(vals, what):
    """ValueError naming the first of vals that is NaN, infinite or beyond +-FLOAT_MAX."""
    for v in vals:
        if not (_FLOAT_MIN <= v <= FLOAT_MAX):  # NaN compares false
            raise ValueError("model artifact has " + what + " of " + str(v) + " (NaN, infinite or too large)")


def _row_bound(w, at, n, lo, lo_at, bias):
    """The largest |hi + (lo >> 7)| that row `at` of a layer can reach (its weights w[at:at+n], the lo plane's
    lo[lo_at:lo_at+n] or none) for inputs within +-32767, its bias added; ValueError when the hi or the lo
    accumulator alone could leave an int32."""
    a_hi = 0
    a_lo = 0
    for i in range(n):
        v = w[at + i]
        a_hi += v if v >= 0 else -v
        if lo is not None:
            v = lo[lo_at + i]
            a_lo += v if v >= 0 else -v
    hi = (bias if bias >= 0 else -bias) + a_hi * mlpq.Q_IN
    lo_sum = a_lo * mlpq.Q_IN
    if hi > ACC_MAX or lo_sum > ACC_MAX:
        raise ValueError(
            "model artifact has weights whose sums could overflow the board's 32-bit accumulators"
        )
    return hi + ((lo_sum + 127) >> 7)


def _weights(m):
    """validate's checks of the tanh table, the accumulators and the outputs: a function of their own, so
    that neither this code nor validate's is one allocation of 1 KB on the board (the load's largest)."""
    for p in m.lut:  # the table's pieces
        for v in p:
            if v < -mlpq.Q_H or v > mlpq.Q_H:
                raise ValueError("model artifact has a tanh table entry of " + str(v) + " (beyond +-32767)")
    h = m.d  # the inputs of the layer at hand
    for layer in [[m.w1, m.b1]] + m.deep:  # each on the previous layer's h activations
        ws, b = layer[0], layer[1]  # its weights: [hi, lo], each a list of arrays of whole rows
        per, pp = mlpq.rows_per_chunk(h), mlpq.rows_per_piece(h)  # b: a list of arrays of pp biases
        for j in range(mlpq.count(b)):
            _row_bound(ws[0][j // per], (j % per) * h, h, ws[1][j // per], (j % per) * h, b[j // pp][j % pp])
        h = mlpq.count(b)
    per = mlpq.rows_per_chunk(h)
    for o in range(m.c):
        k, at = o // per, (o % per) * h
        lo = None if m.w2_lo is None else m.w2_lo[k]
        u = _row_bound(m.w2[k], at, h, lo, at, m.b2[o])
        if m.head == mlpq.HEAD_POSITION:
            r, off = m.r2[o], m.c2[o]
            if u * (r if r >= 0 else -r) + (off if off >= 0 else -off) > POSITION_MAX_M:
                raise ValueError("model artifact has outputs beyond the +-2147 km a POSITION carries")
    if m.head == mlpq.HEAD_CELLS:
        g = m.grid
        for i in (0, 1):
            if (g[2 + i] if g[2 + i] >= 0 else -g[2 + i]) * 32768 + (
                g[i] if g[i] >= 0 else -g[i]
            ) > POSITION_MAX_M:
                raise ValueError("model artifact has centroids beyond the +-2147 km a POSITION carries")


def validate(m, profile=None):
    """Refuse, with ValueError and one sentence, a parsed model (mlpq.Model) the board cannot run as it is.
    With a board profile (a boardprofile dict: the host's; the board knows its heap by MemoryError) also one
    whose resident heap (mlpq.resident_bytes, the fast path) exceeds the profile's model budget."""
    fs = m.feature_set
    known = features.SETS if m.aps is None else mlpq.SCAN_SETS  # an AP table (version 8): a scan model
    if fs not in known:  # repr: whatever bytes the name holds, the sentence stays on one line
        raise ValueError(
            "model artifact has an unknown feature set " + repr(fs) + " (known: " + ", ".join(known) + ")"
        )
    ids = m.anchor_ids
    for i in range(len(ids)):
        for j in range(i):
            if ids[i] == ids[j]:
                raise ValueError("model artifact lists anchor " + str(ids[i]) + " twice")
    want = features.width(fs, len(ids)) if m.aps is None else mlpq.scan_inputs(m)
    if m.d != want or m.h < 1:
        raise ValueError(
            "model artifact has " + str(m.d) + " inputs and " + str(m.h) + " hidden neurons; feature set '"
            + fs + "' with " + str(len(ids)) + " anchors takes " + str(want) + " inputs and a hidden layer"
        )  # fmt: skip
    if not (FLOOR_MIN_DBM <= m.floor_dbm <= 0.0):
        raise ValueError(
            "model artifact has a floor of " + str(m.floor_dbm) + " dBm (it must be in -200 .. 0)"
        )
    _floats(m.in_a, "an input scaling")
    _floats(m.in_c, "an input offset")
    _floats(m.cov, "a covariance")
    if m.head == mlpq.HEAD_POSITION:
        _floats(m.r2, "an output scaling")
        _floats(m.c2, "an output offset")
        _floats(m.bound, "a position bound")  # a clamp: within the outputs' own check below
        if not (m.bound[0] <= m.bound[2] and m.bound[1] <= m.bound[3]):
            raise ValueError("model artifact has an empty position bound")
    else:
        _floats(m.grid, "a centroid grid")
    if m.cov[0] < 0 or m.cov[2] < 0:
        raise ValueError("model artifact has a negative variance in its covariance")
    _weights(m)
    if m.track[11] is not None:  # the field map's checks (trackfieldpart: its code for such a model only)
        try:
            from . import trackfieldpart
        except ImportError:
            import trackfieldpart
        trackfieldpart.check(m)
    if profile is not None:
        need = mlpq.resident_bytes(
            m.d, m.h, m.head, m.c, mlpq.count(m.lut), len(ids), len(fs), True, m.out_planes,
            [mlpq.count(x[1]) for x in m.deep],
            0 if m.aps is None else len(m.aps) // mlpq.AP_BYTES,
        )  # fmt: skip
        if need > profile["model_budget_bytes"]:
            raise ValueError(
                "the model would hold " + str(need) + " bytes of heap on " + profile["name"]
                + " and its model budget is " + str(profile["model_budget_bytes"])
                + " bytes; train a smaller model (fewer hidden neurons, or fewer cells)"
            )  # fmt: skip
