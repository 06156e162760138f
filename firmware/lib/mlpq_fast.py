"""The int8 model's fast path: the dot products in viper, the rest as in mlpq (MicroPython only).

    model = mlpq_fast.FastModel(open("model.mfq", "rb").read())   # same results as mlpq.Model, faster

Viper reads ptr8/ptr16 unsigned, so signs are restored by hand (portable across the ESP32's 32-bit and the
unix port's 64-bit words). tools/bench_infer.py measures it against the plain path.
"""

from array import array

import micropython
import mlpq


@micropython.viper
def _layer(w: ptr8, q: ptr16, n_in: int, n_out: int, acc: ptr32):  # noqa: F821 - viper pointer types
    """acc[j] += sum_i w[j * n_in + i] * q[i] for every output j: int8 x int16 into int32."""
    j = 0
    while j < n_out:
        s = 0
        base = j * n_in
        i = 0
        while i < n_in:
            wv = int(w[base + i])
            if wv > 127:
                wv -= 256
            qv = int(q[i])
            if qv > 32767:
                qv -= 65536
            s += wv * qv
            i += 1
        acc[j] = int(acc[j]) + s
        j += 1


@micropython.viper
def _tanh(t: ptr16, lut: ptr16, top: int, out: ptr16, n: int):  # noqa: F821 - viper pointer types
    """out[j] = the table's tanh at index t[j] / 256, t an int32 array (as mlpq.Model.hidden, in viper)."""
    j = 0
    while j < n:
        hi = int(t[2 * j + 1])  # the int32 as two little-endian halves: a portable sign
        if hi > 32767:
            hi -= 65536
        v = hi * 65536 + int(t[2 * j])
        neg = v < 0
        if neg:
            v = 0 - v
        k = v >> 8
        if k >= top:
            a = int(lut[top])
        else:
            a = int(lut[k])
            a += ((int(lut[k + 1]) - a) * (v & 255) + 128) >> 8
        out[j] = 0 - a if neg else a
        j += 1


class FastModel(mlpq.Model):
    def __init__(self, buf):
        super().__init__(buf)
        self._q = array("h", [0] * self.d)
        self._a = array("h", [0] * self.h)
        self._acc1 = array("i", [0] * (2 * self.h))  # hi accumulators, then lo
        self._t = array("i", [0] * self.h)  # table indices in 1/256 entries
        self._acc2 = array("i", [0] * (2 * self.c))  # C hi accumulators, then C lo: w2's 2C rows

    def hidden(self, q):
        for i in range(self.d):
            self._q[i] = q[i]
        h, acc = self.h, self._acc1
        for j in range(h):
            acc[j] = self.b1[j]
            acc[h + j] = 0
        _layer(self.w1, self._q, self.d, 2 * h, acc)  # pyright: ignore[reportArgumentType]
        t, r1, r1_lo, rnd = self._t, self.r1, self.r1_lo, mlpq._round
        for j in range(h):
            t[j] = rnd(acc[j] * r1[j] + acc[h + j] * r1_lo[j])
        _tanh(t, self.lut, len(self.lut) - 1, self._a, h)  # pyright: ignore[reportArgumentType]
        return self._a

    def outputs(self, a):
        acc, c = self._acc2, self.c
        for o in range(c):
            acc[o] = self.b2[o]
            acc[c + o] = 0
        _layer(self.w2, a, self.h, 2 * c, acc)  # pyright: ignore[reportArgumentType]
        return acc
