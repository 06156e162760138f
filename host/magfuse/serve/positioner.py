"""What a positioning worker runs: a trained model and the step from one FINGERPRINT to a position.

    p = Positioner.from_bundle("model.json")                       # `magfuse train`'s output (an MLP)
    p = Positioner.fit(dataset, "rssi+bxbybz", "kelm", seed=0)     # or any method of the registry, fitted now
    (x, y), cov = p.locate(fp)                                     # a decoded FINGERPRINT; cov (cxx, cxy, cyy)

The inputs are the firmware's own (magfuse.fw.features: from_fingerprint, vector, in the model's anchor
order, FLOOR_DBM for an anchor not heard), scaled with the model's training constants. The covariance is
the model's error covariance on training rows it did not learn from: a bundle's error_cov_m2 (what the
board reports with each POSITION), or, for a method fitted here, its error on one location in five of the
training rows when fitted on the others (then it is fitted on them all).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from magfuse.features import FLOOR_DBM, MinMax
from magfuse.fw import features as fw
from magfuse.learn.bundle import load_bundle
from magfuse.learn.dataset import Dataset
from magfuse.serve.topics import Refused


@dataclass
class Positioner:
    model: Any  # predict(Z (N, F)) -> (N, 2) metres
    scaler: MinMax
    fset: str
    anchor_ids: tuple
    cov: tuple[float, float, float]
    method: str
    floor_dbm: float = FLOOR_DBM

    @classmethod
    def from_bundle(cls, path: str | Path) -> Positioner:
        b, model, scaler = load_bundle(path)
        cxx, cxy, cyy = b["report"].get("error_cov_m2", (1.0, 0.0, 1.0))
        return cls(
            model,
            scaler,
            b["feature_set"],
            tuple(b["anchor_ids"]),
            (cxx, cxy, cyy),
            b["method"],
            float(b.get("floor_dbm", FLOOR_DBM)),
        )

    @classmethod
    def fit(cls, d: Dataset, fset: str, method: str, seed: int = 0) -> Positioner:
        """Fit a registry method on the survey's grid points (every point when it has no grid kind)."""
        from magfuse.learn import methods  # scikit-learn: loaded only when a model is fitted here
        from magfuse.learn.registry import Context

        x = d.features(fset)
        rows = np.flatnonzero(d.kind == "grid") if (d.kind == "grid").any() else np.arange(len(x))
        scaler = MinMax.fit(x[rows])
        z, xy, loc = scaler.transform(x[rows]), d.xy[rows], d.location[rows]
        # The covariance: fitted on the locations of four folds in five, its error on the fifth.
        places = np.unique(loc)
        held = np.isin(
            loc, np.random.default_rng(seed).choice(places, max(1, len(places) // 5), replace=False)
        )
        part, _ = methods.fit(method, Context(d, fset, seed, groups=loc[~held]), z[~held], xy[~held])
        c = np.cov((part.predict(z[held]) - xy[held]).T)
        model, _info = methods.fit(method, Context(d, fset, seed, groups=loc), z, xy)
        return cls(
            model, scaler, fset, tuple(d.anchor_ids), (float(c[0, 0]), float(c[0, 1]), float(c[1, 1])), method
        )

    def inputs(self, fp: dict) -> list[float]:
        """The raw inputs of a FINGERPRINT; Refused when it cannot give them (no anchor of the model's, or
        no magnetometer reading for a magnetic feature set)."""
        reported = {a["id"] for a in fp["anchors"]}
        uses_rssi, _part = fw.parse(self.fset)
        if uses_rssi and not reported.intersection(self.anchor_ids):
            raise Refused(f"reports none of the model's anchors {list(self.anchor_ids)}")
        rssi, mag = fw.from_fingerprint(fp, self.anchor_ids)
        try:
            return fw.vector(self.fset, rssi, mag, self.floor_dbm)
        except ValueError as exc:
            raise Refused(str(exc)) from None

    def locate(self, fp: dict) -> tuple[tuple[float, float], tuple[float, float, float]]:
        """The position of a FINGERPRINT and its covariance: the model's own for this fix where it has one
        (the Bayesian baseline's posterior, plus the model's error covariance), else the model's."""
        z = self.scaler.transform(np.asarray([self.inputs(fp)], dtype=float))
        posterior = getattr(self.model, "posterior", None)  # magfuse.learn.bayes.Bayes.posterior
        if posterior is not None:
            P, C = posterior(z)
            c = C[0]
            cov = (self.cov[0] + c[0, 0], self.cov[1] + c[0, 1], self.cov[2] + c[1, 1])
            return (float(P[0, 0]), float(P[0, 1])), (float(cov[0]), float(cov[1]), float(cov[2]))
        p = np.asarray(self.model.predict(z), dtype=float).reshape(-1)
        return (float(p[0]), float(p[1])), self.cov
