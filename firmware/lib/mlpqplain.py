"""The plain path of mlpq.Model's inference: the host's int8 reference, in plain Python (no viper).

    model = mlpq.Model(data)          # its quantize, hidden, outputs and softmax_sums come here
    x, y = model.predict(vec)         # bit for bit what mlpq_fast.FastModel computes on the board

mlpq.Model imports this module at its first plain inference. The node never does: its model is a
mlpq_fast.FastModel, which overrides all four, so this code (about 2 KB on the 32-bit port) stays off the
booted node's heap. The arithmetic is docs/model-format.md's ("Arithmetic"); the same file runs under
CPython and MicroPython, bit for bit.
"""

try:  # the host imports this file as magfuse.fw.mlpqplain, MicroPython as the top-level mlpqplain
    from . import mlpq
except ImportError:
    import mlpq


def quantize(m, vec):
    """Raw feature vector -> int16 inputs."""
    lim = mlpq.Q_IN
    q = []
    for i in range(m.d):
        z = m.in_a[i] * vec[i] + m.in_c[i]
        q.append(lim if z >= lim else (-lim if z <= -lim else round(z)))
    return q


def hidden(m, q):
    """int16 inputs -> int16 activations of the last hidden layer (every layer in turn, dense)."""
    a = dense(m, m.w1, m.b1, m.m1, m.s1, m.d, q)
    for layer in m.deep:
        a = dense(m, layer[0], layer[1], layer[2], layer[3], len(a), a)
    return a


def dense(m, ws, b, mul, s, d, q):
    """One hidden layer (its weights ws: [hi, lo], each a list of arrays of rows_per_chunk(d) rows; b, mul,
    s lists of arrays of rows_per_piece(d) neurons): neuron j's t = requant(hi + lo >> 7). tanh: t is the
    table index in 1/256 entries; the activation interpolates linearly between the two entries around it,
    with odd symmetry for negative t, and saturates at the table's end. relu: t is the activation, clamped
    to 0 .. Q_H."""
    lut, relu, q_h = m.lut, m.act == mlpq.ACT_RELU, mlpq.Q_H
    shift, mask = mlpq.LUT_SHIFT, mlpq.LUT_MASK
    per, pp = mlpq.rows_per_chunk(d), mlpq.rows_per_piece(d)
    top = mlpq.count(lut) - 1
    last = lut[top >> shift][top & mask] if top >= 0 else 0
    out = []
    for j in range(mlpq.count(b)):
        w, wl = ws[0][j // per], ws[1][j // per]
        k, jp = j // pp, j % pp
        s_hi = b[k][jp]
        s_lo = 0
        base = (j % per) * d
        for i in range(d):
            s_hi += w[base + i] * q[i]
            s_lo += wl[base + i] * q[i]
        t = mlpq.requant(s_hi + (s_lo >> 7), mul[k][jp], s[k][jp])
        if relu:
            out.append(0 if t < 0 else (q_h if t > q_h else t))
            continue
        neg = t < 0
        if neg:
            t = -t
        e = t >> 8
        if e >= top:
            v = last
        else:
            v = lut[e >> shift][e & mask]
            e += 1
            v += ((lut[e >> shift][e & mask] - v) * (t & 255) + 128) >> 8
        out.append(-v if neg else v)
    return out


def outputs(m, a):
    """int16 activations -> the output accumulators: C hi ones (b2 in them), then with two planes C lo ones."""
    h, c = m.h_out, m.c
    acc = list(m.b2) + [0] * (c * (m.out_planes - 1))
    per = mlpq.rows_per_chunk(h)
    for o in range(m.out_planes * c):
        w = (m.w2 if o < c else m.w2_lo)[(o % c) // per]
        base = (o % c % per) * h
        t = 0
        for j in range(h):
            t += w[base + j] * a[j]
        acc[o] += t
    return acc


def softmax_sums(m, acc):
    """The cells head in integers: (sw, sx_hi, sx_lo, sy_hi, sy_lo), the softmax weights' sum and the
    weighted centroid sums split at 2^16 (so each fits an int32 on the board)."""
    c = m.c
    logit = m._logit
    for o in range(c):
        u = acc[o] + (acc[c + o] >> 7) if m.out_planes == 2 else acc[o]
        logit[o] = mlpq.requant(u, m.m2[o], m.s2[o])
    top = max(logit)
    cen, hi_t, lo_t, bits = m.centroids, mlpq.EXP2_HI, mlpq.EXP2_LO, mlpq.LOGIT_BITS
    sw = sxh = sxl = syh = syl = 0
    for o in range(c):
        dd = top - logit[o]
        n = dd >> bits
        if n > 15:
            continue
        p = ((hi_t[(dd >> 5) & 31] * lo_t[dd & 31] + 16384) >> 15) >> n
        sw += p
        v = p * cen[2 * o]
        sxh += v >> 16
        sxl += v & 0xFFFF
        v = p * cen[2 * o + 1]
        syh += v >> 16
        syl += v & 0xFFFF
    return sw, sxh, sxl, syh, syl
