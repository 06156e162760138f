"""The cells head's grid (HMM forward) filter: see track.py, whose for_model() makes it. Its predict, gate,
restart and moments are tracklattice.Lattice's; this module makes the fine lattice over the cells and gives
each square its cell's tempered likelihood.

g = trackgrid.GridFilter(trackgrid.grid_spec(model), track.params_of(model))
x, y, cov, flags = g.step(model.cell_logits(), dt_s, odo)     # floats, as the POSITION frame takes them
flags = g.run(model.cell_logits(), dt_ms, odo_x_mm, odo_y_mm, has_odo)   # the same step, integers only:
                                                               # g.out = x_mm, y_mm, vxx, vxy, vyy, flags

run() allocates nothing on the board (tracklattice.py): every array is made in the constructor.
"""

try:  # the host imports this file as magfuse.fw.trackgrid, the board as the top-level trackgrid
    from .mlpq import new_array
    from .track import DEFAULTS, LATTICE_MAX
    from .tracklattice import KMAX, Lattice, exp2q
except ImportError:
    from mlpq import new_array
    from track import DEFAULTS, LATTICE_MAX
    from tracklattice import KMAX, Lattice, exp2q

SUB = 4  # each cell's square is split into at most SUB x SUB squares (trackgrid.subdivision): the likelihood
#          is one value per cell, and the finer squares are what odometry resolves inside a cell
FINE = 512  # a coarse lattice is split into as many as keep it within FINE squares (1 KB of posterior), a
#             fine one 2 x 2 where that stays within LATTICE_MAX


def grid_spec(model):
    """The grid filter's spec of a cells-head mlpq.Model: (cell_m, nx, ny, lattice, centres_cm), the centres
    the cells' centroids in whole centimetres (x, y per cell)."""
    t = model.track
    g = model.grid
    cen = model.centroids
    cm = new_array("h", 2 * model.c)
    for o in range(model.c):
        cm[2 * o] = round(100 * (g[0] + g[2] * cen[2 * o]))
        cm[2 * o + 1] = round(100 * (g[1] + g[3] * cen[2 * o + 1]))
    return (t[6], t[7], t[8], model.track[9], cm)


def subdivision(nx, ny):
    """How many squares each cell's square splits into along an axis: the most, up to SUB, that keep the
    fine lattice within FINE squares; at least 2 where that stays within LATTICE_MAX; else 1."""
    s = SUB
    while s > 2 and nx * ny * s * s > FINE:
        s -= 1
    return s if nx * ny * s * s <= LATTICE_MAX else 1


class GridFilter(Lattice):
    def __init__(self, spec, params=DEFAULTS):
        cell_m, nx, ny, lattice, cm = spec
        if nx * ny > LATTICE_MAX:
            raise ValueError("a grid of " + str(nx * ny) + " cells is larger than the filter takes")
        s = subdivision(nx, ny)
        self.s, self.fx, self.fy = s, nx * s, ny * s
        self.c = len(lattice)
        self.p = params
        h = cell_m / s  # a square's side, metres
        self.tq = round(params[0] * 256)  # the temperature in 1/256
        self.rho = round(2.718281828459045 ** (-params[3] / 2) * 32768)  # the gate's likelihood ratio, Q15
        # the motion in integers: odometry mm -> 1/256 square (by h16 below), the random walk's and the
        # process noise's variance per ms, the odometry's error per 1/256 square travelled (1/256)
        self.k_v = round(params[1] / (2 * h) * 256)  # (v_max dt / 2) in 1/256 square: dt_ms k_v // 1000
        self.k_q = min(65535, round(params[2] * 256 / (h * h) * 1.024))  # q dt in 1/256 square^2: >> 10
        self.k_s = round(params[4] * 256)
        self.h16 = round(h * 16000)  # a square in 1/16 mm
        self.var_m2 = h * h / 256  # the output's variances: 1/256 square^2 -> m^2
        # the lattice's first edge in mm: the cells are squares of the floor's grid (multiples of cell_m), so
        # cell 0's square index less its lattice index
        self.ox = round((int(cm[0] // (cell_m * 100)) - lattice[0] % nx) * cell_m * 1000)
        self.oy = round((int(cm[1] // (cell_m * 100)) - lattice[0] // nx) * cell_m * 1000)
        self.cell = new_array("h", nx * ny)  # the cell of each of the cells' squares, -1 for none
        for i in range(nx * ny):
            self.cell[i] = -1
        for o in range(self.c):
            self.cell[lattice[o]] = o
        self.nx = nx
        self.a = new_array("h", self.fx * self.fy)  # the posterior on the fine lattice, its largest 2^14
        self.line = new_array("i", max(self.fx, self.fy))  # one row or column of a convolution pass
        self.lik = new_array("H", self.c)  # each cell's tempered likelihood, Q15
        self.g = new_array("i", 2 * KMAX + 1)  # the spread kernel
        self.out = new_array("i", 6)  # x_mm, y_mm, vxx, vxy, vyy (1/256 square^2), flags
        self.reset()

    def _likelihood(self, logits):
        """The tempered likelihood of each cell into lik; the largest is 2^15."""
        c, lik, tq = self.c, self.lik, self.tq
        top = logits[0]
        for o in range(1, c):
            if logits[o] > top:
                top = logits[o]
        for o in range(c):
            d = top - logits[o]
            if d > 524288:
                d = 524288
            lik[o] = exp2q((d * tq) >> 8)

    def _fine(self, x, y):
        """The likelihood of square (x, y) of the fine lattice (its cell's, 0 off the cells), Q15."""
        if x < 0 or y < 0 or x >= self.fx or y >= self.fy:
            return 0
        o = self.cell[(y // self.s) * self.nx + x // self.s]
        return self.lik[o] if o >= 0 else 0
