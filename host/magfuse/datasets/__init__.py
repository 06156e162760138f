"""Real fingerprint data into the store, so train and evaluate run on it as on a survey (docs/datasets.md).

    magfuse import --format generic --db real.sqlite --survey mine fingerprints.csv
    magfuse import --format ipin2016 --db real.sqlite --survey ipin2016 --root ../shared/datasets --aps 8
    magfuse import --format rtt6 --db real.sqlite --survey lab --scenario Laboratory --every 5
    magfuse export-csv --db survey.sqlite --survey lab-1 --out lab-1.csv

One module per format turns a source into anchors and magfuse.records.PointRecord points, checking
everything (an Imported, datasets.reading); only then is the store opened, and the whole survey is written
in one transaction (Store.import_survey), so a bad file, a clash of names or a killed process leaves the
store as it was. This module holds the verbs (`import`, and `export-csv`, whose writer is the generic
format's) and finds a dataset's folder.

- generic: a documented fingerprint CSV (one row per scan), also what `magfuse export-csv` writes.
- ipin2016: the IPIN 2016 Wi-Fi + magnetometer dataset (Barsocchi et al.), both campaigns, read in place.
- rtt6: the 6-scenario RTT/RSS/magnetometer dataset (haiyaoyu), one scenario, read in place.

A dataset's folder is SOURCE when given, else its folder name under --root, else under $MAGFUSE_DATASETS;
nothing is guessed from where the package lies.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import time
from dataclasses import dataclass
from pathlib import Path

from magfuse import checks
from magfuse.datasets import generic, ipin2016, rtt6
from magfuse.datasets.reading import DatasetError, Imported
from magfuse.store import Store
from magfuse.storefile import StoreError, check_writable

FORMATS = ("generic", "ipin2016", "rtt6")
DATASETS_ENV = "MAGFUSE_DATASETS"
FOLDERS = {"ipin2016": ipin2016.FOLDER, "rtt6": rtt6.FOLDER}


# ------------------------------------------------------------------------------------------ locating


def default_root() -> Path | None:
    """The folder holding the datasets when --root is not given: $MAGFUSE_DATASETS, else None."""
    env = os.environ.get(DATASETS_ENV)
    return Path(env) if env else None


def dataset_dir(
    fmt: str, source: str | os.PathLike | None = None, root: str | os.PathLike | None = None
) -> Path:
    """The folder of dataset fmt: source if given, else <root or default_root()>/<its folder name>."""
    if source is not None:
        folder = Path(source)
        where = "as SOURCE"
    else:
        base = Path(root) if root is not None else default_root()
        if base is None:
            raise DatasetError(
                f"where is the {fmt} dataset? Give its folder as SOURCE, or the folder holding the datasets "
                f"with --root DIR or in ${DATASETS_ENV}"
            )
        folder = base / FOLDERS[fmt]
        where = "from --root" if root is not None else f"from ${DATASETS_ENV}"
    if not folder.is_dir():
        raise DatasetError(
            f"the {fmt} dataset folder {folder} ({where}) does not exist; give the folder as SOURCE, "
            f"with --root DIR or in ${DATASETS_ENV}"
        )
    return folder


# ------------------------------------------------------------------------------------------ storing


@dataclass(frozen=True)
class ImportResult:
    survey_id: int
    survey: str
    n_points: int
    summary: str
    seconds: float


def store_imported(db: str | os.PathLike, survey: str, data: Imported) -> int:
    """Write a checked dataset as a new survey in one transaction; a store this call created is removed
    again when that fails, so a failed import leaves nothing behind."""
    db = Path(db)
    existed = db.exists()
    try:
        with Store.open(db, create=True) as st:
            return st.import_survey(survey, data.plan_sha256(), data.anchors, data.points, **data.meta)
    except BaseException:
        if not existed:  # what this call made, if anything; a failure to remove it must not hide why
            for p in (db, db.with_name(db.name + "-wal"), db.with_name(db.name + "-shm")):
                with contextlib.suppress(OSError):
                    if p.exists():
                        p.unlink()
        raise


def _check_free(db: Path, survey: str) -> None:
    """Fail early, before reading a big dataset, when the store already holds that survey name."""
    if not survey or not survey.strip():
        raise DatasetError("a survey needs a non-empty name (--survey)")
    if db.is_dir():
        raise DatasetError(f"store {db} is a folder, not a file")
    if not db.exists():
        check_writable(db)
    elif db.stat().st_size > 0:
        with Store.open(db, create=True) as st:  # create: a store that cannot be written is refused now
            if survey in {s.name for s in st.surveys()}:
                raise DatasetError(
                    f"{db} already holds a survey named '{survey}'; import under another --survey name"
                )


def _import(db, survey: str, read) -> ImportResult:
    db = Path(db)
    t0 = time.perf_counter()
    _check_free(db, survey)
    data = read()
    sid = store_imported(db, survey, data)
    return ImportResult(sid, survey, len(data.points), data.summary(), time.perf_counter() - t0)


def import_generic(path, db, survey: str, missing: float | None = None) -> ImportResult:
    """Import a generic fingerprint CSV as a new survey (docs/datasets.md)."""
    return _import(db, survey, lambda: generic.read(path, missing=missing))


def import_ipin2016(
    folder, db, survey: str, aps: int = 8, ap_ids=None, test_split=(), keep_without_mag: bool = False
) -> ImportResult:
    """Import both campaigns of the IPIN 2016 dataset (in place, from folder) as a new survey."""
    return _import(
        db,
        survey,
        lambda: ipin2016.read(
            folder, aps=aps, ap_ids=ap_ids, test_split=tuple(test_split), keep_without_mag=keep_without_mag
        ),
    )


def import_rtt6(
    folder, db, survey: str, scenario: str, every: int = 1, max_rows=None, tile: float = 1.0, test_split=()
) -> ImportResult:
    """Import one scenario of the rtt6 dataset (in place, from folder) as a new survey."""
    return _import(
        db,
        survey,
        lambda: rtt6.read(
            folder, scenario, every=every, max_rows=max_rows, tile=tile, test_split=tuple(test_split)
        ),
    )


# ----------------------------------------------------------------------------------------------- CLI


def register(sub) -> None:
    _register_export(sub)
    p = sub.add_parser(
        "import",
        help="import a real dataset (generic fingerprint CSV, ipin2016, rtt6) into the store as a survey",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n"
        "  magfuse import --format generic --db real.sqlite --survey mine fingerprints.csv\n"
        "  magfuse import --format generic --db real.sqlite --survey old --missing -100 old.csv\n"
        "  magfuse import --format ipin2016 --db real.sqlite --survey ipin2016 --aps 8\n"
        "  magfuse import --format rtt6 --db real.sqlite --survey lab --scenario Laboratory --every 5\n\n"
        "ipin2016 and rtt6 are read in place from SOURCE, else from the dataset's folder under --root,\n"
        f"${DATASETS_ENV}. Nothing is written unless the whole source is valid; the survey is stored in one\n"
        "transaction. Formats: docs/datasets.md.",
    )
    p.add_argument("--format", required=True, choices=FORMATS, help="the source's format")
    p.add_argument(
        "--db", required=True, type=Path, help="the fingerprint store (SQLite file; created if new)"
    )
    p.add_argument("--survey", required=True, help="name of the new survey")
    p.add_argument("source", nargs="?", default=None, help="the CSV file (generic) or the dataset folder")
    p.add_argument(
        "--root", type=Path, default=None, help=f"folder holding the datasets (else ${DATASETS_ENV})"
    )
    p.add_argument(
        "--missing", type=float, default=None, help="generic: an RSSI value meaning not heard, e.g. -100"
    )
    p.add_argument(
        "--aps", type=int, default=None, help="ipin2016: anchors = the K APs most detected in campaign 1 (8)"
    )
    p.add_argument("--ap-ids", default=None, help="ipin2016: the AP columns to use instead, e.g. 107,106,104")
    p.add_argument(
        "--keep-without-mag",
        action="store_true",
        default=None,
        help="ipin2016: keep the places whose time window holds no magnetometer reading",
    )
    p.add_argument(
        "--scenario", default=None, help="rtt6: the scenario, e.g. Laboratory or 'Conference Room'"
    )
    p.add_argument("--every", type=int, default=None, help="rtt6: keep every N-th sample of each file (1)")
    p.add_argument("--max-rows", type=int, default=None, help="rtt6: keep at most N samples per file")
    p.add_argument("--tile", type=float, default=None, help="rtt6: location tile size, metres (1.0)")
    p.add_argument(
        "--test-split",
        default=None,
        help="ipin2016, rtt6: split labels whose points are stored as kind test, comma-separated, "
        "e.g. m2 (default none: every point is grid)",
    )
    p.set_defaults(func=_run)


_OPTIONS = {
    "missing": ("generic",),
    "aps": ("ipin2016",),
    "ap_ids": ("ipin2016",),
    "keep_without_mag": ("ipin2016",),
    "scenario": ("rtt6",),
    "every": ("rtt6",),
    "max_rows": ("rtt6",),
    "tile": ("rtt6",),
    "test_split": ("ipin2016", "rtt6"),
    "root": ("ipin2016", "rtt6"),
}


def _run(args) -> int:
    for opt, fmts in _OPTIONS.items():
        if getattr(args, opt) is not None and args.format not in fmts:
            flag = "--" + opt.replace("_", "-")
            raise DatasetError(f"{flag} applies to --format {' and '.join(fmts)}, not {args.format}")
    ap_ids = _check_numbers(args)
    test_split = None
    if args.test_split is not None:
        test_split = tuple(s.strip() for s in args.test_split.split(",") if s.strip())
    if args.format == "generic":
        if args.source is None:
            raise DatasetError("--format generic needs the CSV file to import as SOURCE")
        r = import_generic(args.source, args.db, args.survey, missing=args.missing)
    elif args.format == "ipin2016":
        folder = dataset_dir("ipin2016", args.source, args.root)
        r = import_ipin2016(
            folder,
            args.db,
            args.survey,
            aps=8 if args.aps is None else args.aps,
            ap_ids=ap_ids,
            test_split=test_split or (),
            keep_without_mag=bool(args.keep_without_mag),
        )
    else:
        if args.scenario is None:
            raise DatasetError("--format rtt6 needs --scenario, e.g. --scenario Laboratory")
        folder = dataset_dir("rtt6", args.source, args.root)
        r = import_rtt6(
            folder,
            args.db,
            args.survey,
            scenario=args.scenario,
            every=1 if args.every is None else args.every,
            max_rows=args.max_rows,
            tile=1.0 if args.tile is None else args.tile,
            test_split=test_split or (),
        )
    print(f"imported survey {r.survey} into {args.db}: {r.summary} ({r.seconds:.1f} s)")
    return 0


def _check_numbers(args) -> list[int] | None:
    """The numeric options, checked before any file is read; returns the --ap-ids (None without)."""
    if args.missing is not None:
        checks.finite("--missing", args.missing, unit=" dBm")
    for flag, v in (("--aps", args.aps), ("--every", args.every), ("--max-rows", args.max_rows)):
        if v is not None:
            checks.whole(flag, v, 1)
    if args.tile is not None:
        checks.positive("--tile", args.tile, " metres")
    if args.ap_ids is not None:
        try:
            ids = [int(a) for a in args.ap_ids.split(",")]
        except ValueError:
            raise DatasetError(
                f"--ap-ids takes AP column numbers like 107,106,104, not {args.ap_ids!r}"
            ) from None
        for a in ids:
            checks.whole("--ap-ids", a, 1, ipin2016.APS)
        return ids
    return None


def _register_export(sub) -> None:
    p = sub.add_parser(
        "export-csv",
        help="write a stored survey as CSV: one row per point, or one per raw sample",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Examples:\n  magfuse export-csv --db survey.sqlite --out survey.csv\n"
        "  magfuse export-csv --db survey.sqlite --survey lab-1 --samples --out samples.csv\n\n"
        "An empty rssi_<id> cell means the anchor was not heard; empty bx,by,bz mean no magnetometer\n"
        "reading. The format is documented in docs/store.md.",
    )
    p.add_argument("--db", required=True, type=Path, help="the fingerprint store (SQLite file)")
    p.add_argument("--survey", default=None, help="survey name (needed when the store holds several)")
    p.add_argument("--out", required=True, type=Path, help="the CSV file to write")
    p.add_argument("--samples", action="store_true", help="one row per raw sample instead of per point")
    p.set_defaults(func=_export_csv)


def _export_csv(args) -> int:
    checks.output_file(args.out)
    with Store.open(args.db, create=False) as st:
        survey = args.survey
        if survey is None:
            names = [s.name for s in st.surveys()]
            if not names:
                raise StoreError(f"{args.db} holds no survey yet")
            if len(names) > 1:
                raise StoreError(
                    f"{args.db} holds {len(names)} surveys ({', '.join(names)}); choose one with --survey"
                )
            survey = names[0]
        rows = generic.write(st.load_survey(survey, samples=args.samples), args.out, samples=args.samples)
    what = "sample rows" if args.samples else "points"
    print(f"wrote {args.out}: {rows} {what} of survey {survey}")
    return 0
