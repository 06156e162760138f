"""The one exception type a user sees: a clear sentence, a non-zero exit, no traceback."""


class UserError(Exception):
    """Bad input from the user (a file, a flag, a port). The CLI prints it as one sentence and exits 2."""

    exit_code = 2


class CalibrationError(UserError):
    """A magnetometer calibration that cannot be trusted or stored: a dance that outlines no plausible
    ellipsoid, or an M and b of the wrong shape, non-finite or singular. Nothing is written anywhere."""
