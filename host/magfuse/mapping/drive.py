"""A drive in memory: every RSSI and magnetometer sample a moving node took, each with the robot's pose then.

    d = DriveSamples(anchor_ids=(1, 2), anchor_xyz=..., rssi_t_s=..., rssi_xy=..., ...)
    d.n_rssi, d.n_mag, d.duration_s
    w = d.mag_world_ut()                     # (M, 3) each calibrated sample turned into the plan frame
    d.where(mask_fn)                          # the samples taken where mask_fn(xy) is True
    d.save("drive.npz"); DriveSamples.load("drive.npz")

The form (docs/mapping.md, "The drive"): two tables of samples as numpy arrays, one row per sample, in the
order they were taken.

RSSI samples, one per beacon heard (N rows):
  rssi_t_s (N,) s since the drive began; rssi_xy (N, 2) m and rssi_heading_deg (N,) the robot's pose at
  that moment (degrees anticlockwise from the plan's +x axis, as the plan's heading_deg); rssi_anchor (N,)
  the anchor id; rssi_dbm (N,) integer dBm as the ESP32 reports it. A beacon not heard has no row.

Magnetometer samples, one per HMC5883L reading (M rows):
  mag_t_s, mag_xy, mag_heading_deg as above; mag_ut (M, 3) the reading in uT, a row of NaN for an
  overflowed reading; mag_calibrated (M,) the node applied its calibration (eq. 1) to it; mag_world_frame
  (M,) the node rotated it into the plan frame (both as the store's `mag` flags, docs/store.md); gain_code
  the HMC5883L gain code of the drive (None where unknown).

Beside them: anchor_ids (A,) and anchor_xyz (A, 3) m (NaN where unknown), frame ("site": positions in the
site's plan frame; "local": the robot's own map frame, to be aligned with magfuse.mapping.frames), and
source (free text: where the drive came from). A drive is made by magfuse.mapping.simdrive from the
simulator, read from a file written by save(), or built from a store's raw samples.

save() writes an .npz file with these arrays and `format` = FORMAT_VERSION; load() refuses another version
or a file that is not a drive in one sentence (a UserError).
"""

from __future__ import annotations

import os
import zipfile
from collections.abc import Callable
from dataclasses import dataclass, fields, replace
from pathlib import Path

import numpy as np

from magfuse.atomic import atomic_write
from magfuse.errors import UserError

FORMAT_VERSION = 1
FRAMES = ("site", "local")
_RSSI = ("rssi_t_s", "rssi_xy", "rssi_heading_deg", "rssi_anchor", "rssi_dbm")
_MAG = ("mag_t_s", "mag_xy", "mag_heading_deg", "mag_ut", "mag_calibrated", "mag_world_frame")


class DriveError(UserError):
    """A drive file that cannot be read as one, or a drive that cannot be used as asked."""


@dataclass(frozen=True)
class DriveSamples:
    """The samples of one drive (see the module docstring for every field)."""

    anchor_ids: tuple[int, ...]
    anchor_xyz: np.ndarray  # (A, 3) m, NaN where unknown
    rssi_t_s: np.ndarray  # (N,)
    rssi_xy: np.ndarray  # (N, 2) m
    rssi_heading_deg: np.ndarray  # (N,)
    rssi_anchor: np.ndarray  # (N,) int anchor id
    rssi_dbm: np.ndarray  # (N,) int dBm
    mag_t_s: np.ndarray  # (M,)
    mag_xy: np.ndarray  # (M, 2) m
    mag_heading_deg: np.ndarray  # (M,)
    mag_ut: np.ndarray  # (M, 3) uT, NaN rows: overflowed
    mag_calibrated: np.ndarray  # (M,) bool
    mag_world_frame: np.ndarray  # (M,) bool
    gain_code: int | None = None
    frame: str = "site"
    source: str = ""

    def __post_init__(self):
        set_ = object.__setattr__  # frozen: normalise once, here
        set_(self, "anchor_ids", tuple(int(a) for a in self.anchor_ids))
        set_(self, "anchor_xyz", np.asarray(self.anchor_xyz, dtype=float).reshape(-1, 3))
        if len(self.anchor_xyz) != len(self.anchor_ids) or len(set(self.anchor_ids)) != len(self.anchor_ids):
            raise ValueError("a drive needs one position row per anchor and no anchor twice")
        if self.frame not in FRAMES:
            raise ValueError(f"a drive's frame is one of {FRAMES}, not {self.frame!r}")
        for group, n_key in ((_RSSI, "rssi_t_s"), (_MAG, "mag_t_s")):
            n = len(np.asarray(getattr(self, n_key)).reshape(-1))
            for name in group:
                kind = bool if name in ("mag_calibrated", "mag_world_frame") else None
                kind = np.int64 if name in ("rssi_anchor", "rssi_dbm") else kind or float
                cols = {"rssi_xy": 2, "mag_xy": 2, "mag_ut": 3}.get(name)
                a = np.asarray(getattr(self, name), dtype=kind)
                if a.size != n * (cols or 1):
                    raise ValueError(f"a drive's {name} has {a.size} values for {n} samples")
                a = a.reshape(n, cols) if cols else a.reshape(n)
                set_(self, name, a)
        for name in ("rssi_t_s", "rssi_xy", "rssi_heading_deg", "mag_t_s", "mag_xy", "mag_heading_deg"):
            if not np.isfinite(getattr(self, name)).all():
                raise ValueError(f"a drive's {name} must be finite")
        unknown = np.setdiff1d(self.rssi_anchor, self.anchor_ids)
        if len(unknown):
            raise ValueError(f"RSSI samples of anchor {int(unknown[0])}, which is not one of the drive's")

    # ------------------------------------------------------------------------------------ summaries

    @property
    def n_rssi(self) -> int:
        return len(self.rssi_t_s)

    @property
    def n_mag(self) -> int:
        return len(self.mag_t_s)

    @property
    def duration_s(self) -> float:
        t = np.r_[self.rssi_t_s, self.mag_t_s]
        return float(t.max() - t.min()) if len(t) else 0.0

    def mag_world_ut(self) -> np.ndarray:
        """(M, 3) every magnetometer sample in the plan frame, w = Rz(heading) m, as the node's world-frame
        mode turns it (firmware/lib/sampling.py); a sample already in the world frame is kept. A DriveError
        if some sample is neither calibrated nor in the world frame (the robot's own iron turns with it)."""
        raw = ~self.mag_world_frame & ~self.mag_calibrated
        if raw.any():
            raise DriveError(
                f"{int(raw.sum())} of the drive's {self.n_mag} magnetometer samples are uncalibrated; "
                "the world frame needs calibrated samples (calibrate the node first, or bin in the sensor frame)"
            )
        h = np.radians(self.mag_heading_deg)
        c, s = np.cos(h), np.sin(h)
        m = self.mag_ut
        turned = np.column_stack([c * m[:, 0] - s * m[:, 1], s * m[:, 0] + c * m[:, 1], m[:, 2]])
        return np.where(self.mag_world_frame[:, None], m, turned)

    # ---------------------------------------------------------------------------------- derived drives

    def where(self, keep: Callable[[np.ndarray], np.ndarray]) -> DriveSamples:
        """The drive with only the samples taken where keep(xy (K, 2)) -> (K,) bool is True."""
        kr = np.asarray(keep(self.rssi_xy), dtype=bool)
        km = np.asarray(keep(self.mag_xy), dtype=bool)
        return replace(
            self,
            **{n: getattr(self, n)[kr] for n in _RSSI},
            **{n: getattr(self, n)[km] for n in _MAG},
        )

    def moved(self, to_site: Callable[[np.ndarray], np.ndarray], turn_deg: float) -> DriveSamples:
        """The drive in the site frame: every position through to_site (e.g. a Helmert transform's apply),
        every heading turned by turn_deg (the transform's rotation), world-frame field samples turned too."""
        t = np.radians(turn_deg)
        c, s = np.cos(t), np.sin(t)
        m = self.mag_ut
        turned = np.column_stack([c * m[:, 0] - s * m[:, 1], s * m[:, 0] + c * m[:, 1], m[:, 2]])
        return replace(
            self,
            rssi_xy=to_site(self.rssi_xy),
            mag_xy=to_site(self.mag_xy),
            rssi_heading_deg=self.rssi_heading_deg + turn_deg,
            mag_heading_deg=self.mag_heading_deg + turn_deg,
            mag_ut=np.where(self.mag_world_frame[:, None], turned, m),
            frame="site",
        )

    # --------------------------------------------------------------------------------------- files

    def save(self, path: str | os.PathLike) -> None:
        """Write the drive as an .npz file, whole or not at all."""
        arrays = {f.name: getattr(self, f.name) for f in fields(self)}
        arrays["anchor_ids"] = np.asarray(self.anchor_ids, dtype=np.int64)
        arrays["gain_code"] = np.asarray(-1 if self.gain_code is None else self.gain_code)
        arrays["frame"] = np.asarray(self.frame)
        arrays["source"] = np.asarray(self.source)
        arrays["format"] = np.asarray(FORMAT_VERSION)
        with atomic_write(path, "wb") as f:
            np.savez_compressed(f, **arrays)  # pyright: ignore[reportArgumentType]

    @classmethod
    def load(cls, path: str | os.PathLike) -> DriveSamples:
        """A drive written by save(); one sentence (DriveError) for a file that is not one."""
        path = Path(path)
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {k: z[k] for k in z.files}
        except FileNotFoundError:
            raise DriveError(f"there is no drive file {path}") from None
        except IsADirectoryError:
            raise DriveError(f"{path} is a folder, not a drive file") from None
        except (OSError, ValueError, zipfile.BadZipFile, EOFError):
            raise DriveError(f"{path} is not a drive file (an .npz written by magfuse)") from None
        version = data.get("format")
        if version is None or version.shape != ():
            raise DriveError(f"{path} is not a drive file (it has no format version)")
        if int(version) != FORMAT_VERSION:
            raise DriveError(f"{path} is drive format {int(version)}; this magfuse reads {FORMAT_VERSION}")
        names = [f.name for f in fields(cls)]
        missing = [n for n in names if n not in data]
        if missing:
            raise DriveError(f"{path} is not a complete drive file: it has no {missing[0]}")
        gain = int(data["gain_code"])
        kw = {n: data[n] for n in names}
        kw.update(gain_code=None if gain < 0 else gain, frame=str(data["frame"]), source=str(data["source"]))
        try:
            return cls(**kw)
        except ValueError as exc:
            raise DriveError(f"{path} is not a valid drive: {exc}") from None
