"""Weight Quick Selection (WQS), paper 002 Algorithm 1: per-type thresholds vote, three best points combined.

It registers itself in magfuse.learn.registry (magfuse.learn.baseline.register_baseline); docs/baselines.md
says how its deltas and tie-break differ from the paper.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from magfuse.learn.baseline import Baseline, as_cols, cv_rows, kfolds, register_baseline

__all__ = ["WQS"]


@register_baseline
class WQS(Baseline):
    """Weight Quick Selection, paper 002 Algorithm 1: per-type thresholds vote, three best points combined.

    For a query, each reference point j gets w_j = the number of features i with |x_i - ref_ji| < delta of
    the feature's signal type (RSSI, magnetic, other). The three points with the largest w (ties broken by the
    smaller sum of |x_i - ref_ji| / delta_i, which the paper leaves open) are combined as printed:
    P = ((w1 + w2) P1 + (w2 + w3) P2 + (w1 + w3) P3) / (2 (w1 + w2 + w3)); equal weights if all are 0.
    The paper's deltas are in raw units (WiFi 5 dBm, magnetic 100); X here is scaled to [-1, 1], so each
    type's delta is picked by k-fold CV on the training data from DELTA_GRID unless given (on a seeded random
    subset of `max_cv_points` training rows when there are more).
    """

    name = "wqs"
    context = ("seed", "rssi_cols", "mag_cols")
    DELTA_GRID = (0.05, 0.1, 0.2, 0.4, 0.8)

    def __init__(
        self,
        rssi_cols: Sequence[int] | None = None,
        mag_cols: Sequence[int] | None = None,
        deltas: dict[str, float] | None = None,
        cv_folds: int = 5,
        max_cv_points: int = 1500,
        seed: int = 0,
    ):
        super().__init__(seed)
        self.rssi_cols, self.mag_cols = as_cols(rssi_cols), as_cols(mag_cols)
        overlap = set(self.rssi_cols or ()) & set(self.mag_cols or ())
        if overlap:
            raise ValueError(f"columns {sorted(overlap)} are in both rssi_cols and mag_cols")
        self.deltas = None if deltas is None else {str(k): float(v) for k, v in deltas.items()}
        self.cv_folds, self.max_cv_points = int(cv_folds), int(max_cv_points)

    def _groups(self, n_features: int) -> dict[str, list[int]]:
        rssi, mag = self.rssi_cols or [], self.mag_cols or []
        for c in rssi + mag:
            if not 0 <= c < n_features:
                raise ValueError(f"column {c} is out of range for X with {n_features} columns")
        other = [c for c in range(n_features) if c not in set(rssi) | set(mag)]
        groups = {"rssi": rssi, "mag": mag, "other": other}
        return {g: cols for g, cols in groups.items() if cols}

    @staticmethod
    def _combine(Yref: np.ndarray, absdiff: np.ndarray, delta_vec: np.ndarray) -> np.ndarray:
        """absdiff: (Q, R, F) |x - ref|; returns (Q, 2) WQS positions."""
        ratio = absdiff / delta_vec
        w = (ratio < 1.0).sum(axis=2).astype(float)
        l1 = ratio.sum(axis=2)
        key = w - l1 / (l1.max(axis=1, keepdims=True) + 1.0)  # ties in w broken by smaller l1, stays in w
        top = np.argpartition(-key, 2, axis=1)[:, :3] if key.shape[1] > 3 else np.argsort(-key, axis=1)
        order = np.argsort(-np.take_along_axis(key, top, axis=1), axis=1, kind="stable")
        top = np.take_along_axis(top, order, axis=1)
        if top.shape[1] < 3:
            top = np.concatenate([top, np.repeat(top[:, -1:], 3 - top.shape[1], axis=1)], axis=1)
        w1, w2, w3 = (np.take_along_axis(w, top[:, i : i + 1], axis=1)[:, 0] for i in range(3))
        P1, P2, P3 = (Yref[top[:, i]] for i in range(3))
        total = 2.0 * (w1 + w2 + w3)
        out = ((w1 + w2)[:, None] * P1 + (w2 + w3)[:, None] * P2 + (w1 + w3)[:, None] * P3) / np.where(
            total > 0, total, 1.0
        )[:, None]
        zero = total == 0
        out[zero] = (P1[zero] + P2[zero] + P3[zero]) / 3.0
        return out

    @staticmethod
    def _chunks(n_query: int, ref_size: int) -> range:
        """Query-row chunk starts so one (chunk, R, F) array stays near 2 M floats (16 MB)."""
        return range(0, n_query, max(1, min(512, int(2e6 // max(1, ref_size)))))

    def _predict_with(self, Xref, Yref, Xq, delta_vec) -> np.ndarray:
        out = np.empty((len(Xq), 2))
        starts = self._chunks(len(Xq), Xref.size)
        for s in starts:
            sl = slice(s, s + starts.step)
            out[sl] = self._combine(Yref, np.abs(Xq[sl, None, :] - Xref[None, :, :]), delta_vec)
        return out

    def _delta_vec(
        self, groups: dict[str, list[int]], deltas: dict[str, float], n_features: int
    ) -> np.ndarray:
        v = np.empty(n_features)
        for g, cols in groups.items():
            v[cols] = deltas[g]
        return v

    def _fit(self, X, Y):
        groups = self._groups(X.shape[1])
        if self.deltas is not None:
            missing = [g for g in groups if g not in self.deltas]
            if missing:
                raise ValueError(f"deltas lacks a threshold for signal type(s) {missing}")
            deltas = {g: self.deltas[g] for g in groups}
        else:
            names = list(groups)
            combos = [{}]
            for g in names:
                combos = [{**c, g: d} for c in combos for d in self.DELTA_GRID]
            vecs = [self._delta_vec(groups, c, X.shape[1]) for c in combos]
            rows = cv_rows(len(X), self.max_cv_points, self.seed)
            Xc, Yc = X[rows], Y[rows]
            scores = np.zeros(len(combos))
            for tr, va in kfolds(len(rows), self.cv_folds, self.seed):
                starts = self._chunks(len(va), Xc[tr].size)
                for s in starts:
                    q = va[s : s + starts.step]
                    ad = np.abs(Xc[q][:, None, :] - Xc[tr][None, :, :])
                    for i, v in enumerate(vecs):
                        err = np.linalg.norm(self._combine(Yc[tr], ad, v) - Yc[q], axis=1)
                        scores[i] += err.sum() / len(rows)
            best = min(range(len(combos)), key=lambda i: (float(scores[i]), i))
            deltas = combos[best]
            self.chosen_["cv_error_m"] = round(scores[best], 4)
        self.chosen_["deltas"] = deltas
        self.chosen_["groups"] = groups
        self.delta_vec_ = self._delta_vec(groups, deltas, X.shape[1])
        self.X_, self.Y_ = X.copy(), Y.copy()

    def _predict(self, X):
        return self._predict_with(self.X_, self.Y_, X, self.delta_vec_)

    def _settings(self):
        return {
            "seed": self.seed,
            "rssi_cols": self.rssi_cols,
            "mag_cols": self.mag_cols,
            "deltas": self.deltas if self.deltas is not None else f"cv over {list(self.DELTA_GRID)} per type",
            "cv_folds": self.cv_folds,
            "max_cv_points": self.max_cv_points,
            "top": 3,
        }
