"""The node's tracking filters: consecutive fixes of a moving robot tied together (no I/O, no allocation
that grows with the model: every array is allocated once, in the constructor).

    f = track.for_model(model)               # the model's head's filter, its artifact's parameters
    f.step(meas, dt_s, odo)                  # -> (x_m, y_m, (cov_xx, cov_xy, cov_yy), flags)
    f.reset()                                # forget the track: the next step starts from its fix

    g = trackgrid.GridFilter(spec, params)   # the cells head: a grid (HMM forward) filter over the cells
    g.step(logits, dt_s, odo=None)           # logits: the model's C integer cell logits (1/1024 of a base-2
                                             # exponent: mlpq.Model.cell_logits() after an inference)
    k = trackkf.KalmanFilter(params)         # the position head: a constant-velocity Kalman filter
    k.step((x, y), (cxx, cxy, cyy), dt_s, odo=None)
    k.run(x_mm, y_mm, cxx, cxy, cyy, dt_ms, odo_x_mm, odo_y_mm, has_odo)   # the same in integers (mm^2)
    h = trackfield.FieldFilter(model.track[11], params_of(model), model.cov)   # a position model with the
    h.given(field_ut, heading_cdeg); h.run(x_mm, y_mm, ...)   # field map (version 10), for_model's in the
                                             # Kalman filter's place: the fix's field, then as it

params = (temperature, v_max_mps, q, gate, odo_sigma_frac, reinit_after), defaults DEFAULTS; spec =
(cell_m, nx, ny, lattice, centres_cm) as trackgrid.grid_spec() builds it from an artifact. odo = (dx_m, dy_m), the
robot's displacement since the previous fix in the plan (world) frame, or None. The host's twin is
magfuse.track (the grid filter this very code under CPython, the Kalman filter in numpy; the same numbers:
tests/vectors/track.json under CPython and both MicroPython ports).

**Grid filter** (docs/model-format.md, "Tracking"). The cells of an mlp-cells model are squares of cell_m
on the floor's grid; the posterior lives on their bounding lattice (nx x ny, cell o at lattice[o]), each
square split s x s (trackgrid.subdivision: up to 4 x 4 on a coarse lattice, 2 x 2 on a fine one; the
finer squares are what odometry resolves inside a cell), as integers, the largest 2^14, with an
offset r (under half a fine square per axis) between the lattice and the floor. Predict: odometry moves
the posterior by whole squares and keeps the remainder in r; then a separable convolution by a discrete kernel of variance var (in
squares^2): three taps (a, 1 - 2a, a), a = var / 2, up to var = 1/2, a sampled Gaussian above (at most KMAX
squares each side). var = ((odo_sigma_frac |odo|)^2 + q dt) / h^2 with odometry, ((v_max dt / 2)^2 + q dt)
/ h^2 without (a random walk whose 2-sigma step is v_max dt), h the fine square's side. Update: each square's
prior times the likelihood of its cell at the square moved by r (bilinear between squares),
2^(-temperature d / 1024), d the logit's distance from the largest (the softmax's probability raised to the
temperature), then normalised to a largest of 2^14. Output: the posterior mean of the squares' centres plus
r, and its covariance, plus h^2 / 12 on each axis (a square is not a point).

**Kalman filter.** State x, y, vx, vy. Predict: constant velocity with white acceleration of spectral
density q (m^2/s^3), or with odometry the position moved by it (variance (odo_sigma_frac |odo|)^2 + q dt
each axis) and the velocity set to odo / dt. Update by the fix with the model's covariance divided by the
temperature as its noise (a Gaussian likelihood raised to it), that taken as diag(xx + |xy|, yy + |xy|),
a bound above it; the speed is kept at most v_max. So it is two filters of (position, velocity), one per
axis (trackkf.py).

**Outliers and divergence.** A fix is an outlier when its Mahalanobis distance^2 from the prediction
exceeds gate (Kalman), or when the prior's expected likelihood is below exp(-gate / 2) of the likelihood's
largest (grid: the same threshold for a Gaussian); an outlier is not applied (FLAG_OUTLIER: the output is
the prediction). After reinit_after outliers in a row the filter takes the fix alone (FLAG_REINIT: the
first step, and a kidnapped robot). Every output carries FLAG_FILTERED.

Arithmetic: the grid filter in small integers only (every value below 2^30 on a 32-bit board):
GridFilter.run() takes the logits, dt in ms and odometry in mm and fills its preallocated out; it allocates
nothing (tests/test_track.py), step() and the Tracker give its result in floats. The Kalman filter
likewise: KalmanFilter.run() takes the fix in mm and its covariance in mm^2, fills its preallocated out and
allocates nothing (fixed point, every value below 2^30). Under CPython and the unix ports both agree bit
for bit; the ESP32's single-precision floats can move a rounding step of the constants made from the
parameters.
"""

try:  # the host imports this file as magfuse.fw.track, the board as the top-level track
    from .mlpq import HEAD_CELLS, TRACK_LATTICE_MAX
except ImportError:
    from mlpq import HEAD_CELLS, TRACK_LATTICE_MAX

# temperature, v_max_mps, q, gate, odo_sigma_frac, reinit_after: the artifact's when it has them
DEFAULTS = (1.0, 1.0, 0.05, 13.8, 0.03, 3)
LATTICE_MAX = TRACK_LATTICE_MAX  # the largest lattice a grid filter takes (fine squares, trackgrid.SUB)


def params_of(model):
    """The filter parameters of a model's tracking section (model.track)."""
    t = model.track
    return (t[0], t[1], t[2], t[3], t[4], t[5])


def for_model(model):
    """The filter of a model's head, with its tracking section's parameters; None for a cells model whose
    cells have no grid (nx = ny = 0). Each filter is a module of its own, imported here: the board holds
    the code of the one its model needs: a version-10 model's (its field map's part) is the field filter,
    trackfield.FieldFilter, in the Kalman filter's place."""
    if model.track[11] is not None:
        try:
            from . import trackfield
        except ImportError:
            import trackfield
        return trackfield.FieldFilter(model.track[11], params_of(model), model.cov)
    try:
        from . import trackgrid, trackkf
    except ImportError:
        if model.head == HEAD_CELLS:
            import trackgrid
        else:
            import trackkf
    if model.head == HEAD_CELLS:
        if not model.track[7]:
            return None
        return trackgrid.GridFilter(trackgrid.grid_spec(model), params_of(model))  # pyright: ignore[reportPossiblyUnbound]
    return trackkf.KalmanFilter(params_of(model))  # pyright: ignore[reportPossiblyUnbound]


class Tracker:
    """The node's side of tracking (positioning.py): the filter of the running model, made as the model loads
    (positioning.Positioner.loaded sets .filter; prepare() makes it where none was made and says why there is
    none), and the odometry (SET_ODOMETRY) summed between two fixes.

        t = track.Tracker()
        why = t.prepare(model)                    # None, or why the model has no filter on this board
        t.odometry(dx_m, dy_m)                    # each SET_ODOMETRY: a plan-frame displacement
        x, y, cov, flags = t.fix(model, x, y, cov, now_ms, ticks_diff)   # after locate.estimate's inference
        t.drop()                                  # the model is let go: so is its filter
    """

    def __init__(self):
        self.filter = None
        self.dx = self.dy = 0.0
        self.moved = False  # an odometry since the previous fix
        self.last = None  # the tick of the previous fix

    def drop(self):
        self.filter = None
        self.reset()

    def reset(self):
        """A new track: the next fix starts it; the odometry summed so far is forgotten."""
        if self.filter is not None:
            self.filter.reset()
        self.dx = self.dy = 0.0
        self.moved = False
        self.last = None

    def odometry(self, dx, dy):
        self.dx += dx
        self.dy += dy
        self.moved = True

    def prepare(self, model):
        """The model's filter, made if it was not as the model loaded: None, or why there is none (one
        sentence)."""
        if self.filter is None:
            try:
                self.filter = for_model(model)
            except MemoryError:
                self.filter = None
                return "the tracking filter does not fit this board's heap beside the model"
            if self.filter is None:
                return "the model's cells have no grid for the tracking filter"
        return None

    def fix(self, model, x, y, cov, now, ticks_diff):
        """The filtered fix of the model's last inference (its single-shot x, y, cov): (x, y, cov, flags).
        Without a filter (prepare() said why) the fix unchanged, flags 0."""
        f = self.filter
        if f is None:
            return x, y, cov, 0
        dt_ms = 0 if self.last is None else ticks_diff(now, self.last)
        self.last = now
        moved = self.moved
        self.moved = False
        ox, oy = round(self.dx * 1000), round(self.dy * 1000)
        self.dx = self.dy = 0.0
        # either filter in integers: its run() allocates nothing
        if model.head == HEAD_CELLS:
            f.run(model.cell_logits(), dt_ms, ox, oy, moved)  # pyright: ignore[reportCallIssue]
        else:
            a, b, c = round(cov[0] * 1000000), round(cov[1] * 1000000), round(cov[2] * 1000000)  # mm^2
            f.run(round(x * 1000), round(y * 1000), a, b, c, dt_ms, ox, oy, moved)  # pyright: ignore[reportCallIssue]
        return f.result()  # pyright: ignore[reportAttributeAccessIssue]
