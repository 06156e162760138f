"""Position errors and their statistics (Sarcevic et al. 2023, eq. 4-7), in metres."""

from __future__ import annotations

import numpy as np


def errors_m(pred: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """E_i of eq. 5: the Euclidean error of each point."""
    return np.hypot(pred[:, 0] - truth[:, 0], pred[:, 1] - truth[:, 1])


def metrics(err: np.ndarray) -> dict:
    """MAE (eq. 4), STD (eq. 6, with M - 1), RMSE (eq. 7), median and p90 of the errors, in metres."""
    e = np.asarray(err, dtype=float)
    return {
        "n": int(len(e)),
        "mae": float(e.mean()),
        "std": float(e.std(ddof=1)) if len(e) > 1 else 0.0,
        "rmse": float(np.sqrt(np.mean(e**2))),
        "median": float(np.median(e)),
        "p90": float(np.percentile(e, 90)),
    }
