"""The compass's stand-in for odometry: a robot's displacement between two fixes as v dt along the heading
its node's own magnetometer gives, for a robot that reports no odometry (docs/tracking.md, "Without
odometry: the node's compass").

c = trackcompass.Compass(rc, rs, v_mm_s, still_nt)   # cos and sin of ref in Q14, the speed in mm/s, the
                                     # field's change below which the robot stands still (nT; integers)
c.run(mx, my, mz, dt_ms)  # the fix's calibrated sensor-frame field (nT) and the ms since the previous fix:
                          # c.out = dx_mm, dy_mm (plan frame), state (MOVING, STILL: no displacement, or
                          # NO_FIELD: no horizontal field, no displacement)
c.reset()                 # a new track: the next fix has no previous field
c = trackcompass.of_model(model)   # a version-9 artifact's part (mlpq.Model.track[10])
c.feed(tracker, win, node, now, ticks_diff)  # the node (positioning.py), before track.Tracker.fix:
                          # the displacement of the fix's field as its odometry, unless a SET_ODOMETRY came
c.give(tracker, mag, now, ticks_diff)        # the same with the fix's field (nT) given

The heading h of a level robot is the field's direction in the plan, ref (learnt from the survey, whose
field is in the plan frame), less its direction in the sensor frame: (cos h, sin h) = (rc mx + rs my,
rs mx - rc my) / |m| with (rc, rs) = (cos ref, sin ref), given in Q14 (so board and host take the same
integers: the host computes them, magfuse.compasstrack.integers). Not odometry: no encoder and no gyro,
only the node's magnetometer, so near steel the heading is off by the field's local bend, and the speed v is the
training tracks' mean, not measured: the filter takes the displacement with the error per metre it was
fitted with on training tracks (odo_sigma_frac). A robot standing still would be moved all the same, so
where the field has changed by less than still_nt since the previous fix (a robot at rest reads the same
field up to the sensor's noise; one driving reads the floor's field change), the displacement is 0.

run() allocates nothing: integers only, every value below 2^30 (the field scaled below 2^14 per axis, the
field's change clamped within 2^14 per axis, the unit vector in Q14, the displacement at most MAX_ODO_MM).
"""

try:  # the host imports this file as magfuse.fw.trackcompass, the board as the top-level trackcompass
    from .mlpq import new_array
    from .sampling import isqrt, mag_stats
except ImportError:
    from mlpq import new_array
    from sampling import isqrt, mag_stats

MAX_DT_MS = 10000  # a step's motion is that of at most 10 s, as the filters take it
MAX_ODO_MM = 20000  # and at most 20 m
ONE = 16384  # Q14
FIELD_MAX = 16384  # the field is halved until each axis is below this


MOVING, STILL, NO_FIELD = 1, 2, 0  # run()'s state
VERSION = 9  # the artifact version with the compass's part (mlpq reads it: docs/model-format.md)
PART_BYTES = 8  # the part: rc, rs (Q14), v_mm_s, still_nt, i16 each, after the tracking section


def of_model(model):
    """The Compass of an artifact's compass part (mlpq.Model.track[10]: rc, rs, v_mm_s, still_nt)."""
    c = model.track[10]
    return Compass(c[0], c[1], c[2], c[3])


class Compass:
    def __init__(self, rc, rs, v_mm_s, still_nt=0):
        self.rc = max(-ONE, min(ONE, rc))
        self.rs = max(-ONE, min(ONE, rs))
        self.v = max(0, min(16383, v_mm_s))
        self.still = max(0, min(FIELD_MAX - 1, still_nt))
        self.out = new_array("i", 3)
        self.prev = new_array("i", 3)  # the previous fix's field, nT
        self.reset()

    def reset(self):
        self.started = False

    def run(self, mx, my, mz, dt_ms):
        """The displacement since the previous fix (mm, plan frame) and the state in self.out; returns it."""
        o, p = self.out, self.prev
        a = min(max(mx - p[0], 1 - FIELD_MAX), FIELD_MAX - 1)
        b = min(max(my - p[1], 1 - FIELD_MAX), FIELD_MAX - 1)
        c = min(max(mz - p[2], 1 - FIELD_MAX), FIELD_MAX - 1)
        still = self.started and a * a + b * b + c * c < self.still * self.still
        p[0], p[1], p[2] = mx, my, mz
        self.started = True
        while mx >= FIELD_MAX or mx <= -FIELD_MAX or my >= FIELD_MAX or my <= -FIELD_MAX:
            mx >>= 1
            my >>= 1
        n = isqrt(mx * mx + my * my)
        if n == 0 or still:
            o[0] = o[1] = 0
            o[2] = STILL if n else NO_FIELD
            return o[2]
        d = min((self.v * min(max(dt_ms, 0), MAX_DT_MS) + 500) // 1000, MAX_ODO_MM)
        ux = (self.rc * mx + self.rs * my) // n  # cos h, sin h in Q14
        uy = (self.rs * mx - self.rc * my) // n
        o[0] = (d * ux + 8192) >> 14
        o[1] = (d * uy + 8192) >> 14
        o[2] = MOVING
        return MOVING

    def feed(self, tracker, win, node, now, ticks_diff):
        """Before track.Tracker tracker's fix at tick now: the fix's field (the window win's magnetometer
        samples, their calibrated mean in the sensor frame in nT, as a FINGERPRINT's without a heading:
        sampling.mag_stats with node.cal) through run(), and its displacement given to the tracker as
        odometry for a fix after the track's first when no SET_ODOMETRY came since the previous one (0, 0
        without a field), as magfuse.compasstrack.displacements gives them to the host's filters. A
        SET_ODOMETRY wins. A board without a magnetometer gives none. A track's first fix compares its
        field with none (run's still test is moot: that fix takes no odometry)."""
        if node.mag is None:
            return  # a board without a magnetometer: the filter's own motion model, as without the compass
        mag = mag_stats(win.mag_samples(), node.mag.gain, node.cal)[1] if win.mag_count else None
        self.give(tracker, mag, now, ticks_diff)

    def give(self, tracker, mag, now, ticks_diff):
        """feed() with the fix's field mag (nT, x, y, z; None: none) given."""
        first = tracker.last is None
        if mag is not None:
            self.run(mag[0], mag[1], mag[2], 0 if first else ticks_diff(now, tracker.last))
        if not (first or tracker.moved):
            o = self.out
            tracker.odometry(o[0] / 1000 if mag else 0.0, o[1] / 1000 if mag else 0.0)
