"""The host's bad-input table: for every `magfuse` verb, bad arguments and bad files, as data.

    from bad_inputs import CASES
    from bad_input_runner import Fixtures, run_case
    outcome = run_case(CASES[0], folder, Fixtures())   # exit status, stderr, traceback, files changed

Each case is a command line run in a folder of its own, the files that folder holds first (literal text,
or a fixture of bad_input_runner.Fixtures changed for the case) and a fragment of the one sentence it must
end with (exit status 2, nothing created or changed: bad_input_runner.Outcome.clear). Serial ports that do
not exist (/dev/nonexistent) show that arguments are checked before a port is opened; `{port}` is a
simulated mobile node running the firmware (needs "board") or a scripted pseudo-terminal peer that sends
what no firmware would (needs "peer"), and `ro/` is a read-only mount (needs "rofs").
"""

from __future__ import annotations

from bad_input_runner import (
    Case,
    Fixtures,
    bundle_with,
    corrupt_page,
    csv_rows,
    fixture,
    position_frame,
    rofs_available,
    run_table,
    tally,
)
from scan_store_helpers import write_scan_store

NO_PORT = "--port /dev/nonexistent"
STORE = (("survey.sqlite", fixture("survey.sqlite")),)
TWO = (("two.sqlite", fixture("two.sqlite")),)
CORRUPT = (("survey.sqlite", corrupt_page("survey.sqlite")),)
NOT_STORE = (("survey.sqlite", "this is a text file\n"),)
BUNDLE = (("model.json", fixture("model.json")),)
MFQ = (("model.mfq", fixture("model.mfq")),)
PLAN = (("plan.csv", fixture("plan.csv")),)
CSV = (("survey.csv", fixture("survey.csv")),)
RO_STORE = (("ro/survey.sqlite", fixture("survey.sqlite")),)
SUB = ("sub/keep", "x")  # a folder where a file is expected
HEAD = "seq,kind,x,y,heading_deg"


def _plan(*rows: str, header: str = "seq,kind,x,y") -> tuple:
    return (("plan.csv", "\n".join((header, *rows)) + "\n"),)


def _csv(*rows: str, header: str = "seq,kind,x,y,rssi_1,bx,by,bz") -> tuple:
    return (("in.csv", csv_rows(*rows, header=header)),)


def _scan_store(fx: Fixtures) -> bytes:
    """A scan-only survey of the simulated office (24 APs, one floor), written once per table run."""
    path = fx.dir / "scans.sqlite"
    if not path.exists():
        write_scan_store(path, "office", seed=0, spacing_m=4.0)
    return path.read_bytes()


SCANS = (("scans.sqlite", _scan_store),)


def _bundle(edit) -> tuple:
    return (("model.json", bundle_with(edit)),)


def _set(path: str, value):
    """An edit of the bundle dict: the key path a.b.c set to value (or deleted when value is _DELETE)."""

    def edit(b: dict) -> None:
        *parents, last = path.split(".")
        for k in parents:
            b = b[k]
        if value is _DELETE:
            del b[last]
        else:
            b[last] = value

    return edit


def _weight(value: float):
    """An edit of the bundle dict: the first input weight of the first hidden neuron set to value."""
    return lambda b: b["model"]["W1"][0].__setitem__(0, value)


def _position(payload: bytes):
    """What the peer sends after HELLO: one CRC-valid POSITION frame carrying payload."""
    return lambda: position_frame(payload)


_DELETE = object()
GOOD_ROW = "0,grid,0,0,-50,20,1,40"


def _cases() -> list[Case]:
    c: list[Case] = []

    def add(id_: str, argv: str, expect: str, files=(), **kw) -> None:
        c.append(Case(id_, argv, expect, tuple(files), **kw))

    # --------------------------------------------------------------------------------- the command
    add("no-verb", "", "required")
    add("unknown-verb", "fly", "invalid choice")
    add("unknown-option", "plan check p.csv --bogus", "unrecognized")

    # ----------------------------------------------------------------------------------- plan grid
    grid = "plan grid --scenario room --out p.csv"
    add("grid-step-fine", grid + " --step 1e-3", "grid points")
    add("grid-step-zero", grid + " --step 0", "positive")
    add("grid-step-negative", grid + " --step -1", "positive")
    add("grid-step-nan", grid + " --step nan", "positive")
    add("grid-step-inf", grid + " --step inf", "positive")
    add("grid-step-text", grid + " --step x", "invalid float")
    add("grid-heading-nan", grid + " --heading nan", "finite")
    add("grid-heading-inf", grid + " --heading 1e400", "finite")
    add("grid-heading-720", grid + " --heading 720", "-360..360")
    add("grid-scenario-unknown", "plan grid --scenario nope --out p.csv", "nope")
    add("grid-scenario-missing-toml", "plan grid --scenario gone.toml --out p.csv", "gone.toml")
    add("grid-scenario-bad-toml", "plan grid --scenario b.toml --out p.csv", "b.toml", [("b.toml", "[[[\n")])
    add("grid-out-no-folder", "plan grid --scenario room --out nodir/p.csv", "does not exist")
    add("grid-out-folder", "plan grid --scenario room --out sub", "folder", [("sub/keep", "x")])
    add("grid-no-out", "plan grid --scenario room", "required")

    # ---------------------------------------------------------------------------------- plan check
    chk = "plan check plan.csv"
    add("check-missing", "plan check gone.csv", "does not exist")
    add("check-folder", "plan check sub", "sub", [("sub/keep", "x")])
    add("check-empty", chk, "empty", [("plan.csv", "")])
    add("check-header-only", chk, "no points", _plan())
    add("check-bad-header", chk, "header", _plan("0,grid,1,1", header="a,b,c,d"))
    add("check-no-header", chk, "header is missing", [("plan.csv", "0,grid,1,1\n")])
    add("check-seq-2e32", chk, "4294967295", _plan("4294967296,grid,1,1"))
    add("check-seq-1e23", chk, "4294967295", _plan(f"{10**23},grid,1,1"))
    add("check-seq-negative", chk, "negative", _plan("-1,grid,1,1"))
    add("check-seq-fraction", chk, "whole number", _plan("1.5,grid,1,1"))
    add("check-seq-twice", chk, "already used", _plan("0,grid,1,1", "0,grid,2,2"))
    add("check-kind", chk, "neither grid nor test", _plan("0,wall,1,1"))
    add("check-x-nan", chk, "finite", _plan("0,grid,nan,1"))
    add("check-x-inf", chk, "finite", _plan("0,grid,1e400,1"))
    add("check-y-text", chk, "not a number", _plan("0,grid,1,y"))
    add("check-columns", chk, "columns", _plan("0,grid,1"))
    add("check-heading-inf", chk, "finite", _plan("0,grid,1,1,inf", header=HEAD))
    add("check-heading-720", chk, "-360..360", _plan("0,grid,1,1,720", header=HEAD))
    add("check-not-utf8", chk, "UTF-8", [("plan.csv", b"seq,kind,x,y\n0,grid,\xff,1\n")])
    add("check-nul", chk, "CSV", [("plan.csv", "seq,kind,x,y\n0,grid,1\x00,1\n")])

    # ------------------------------------------------------------------------------------- collect
    cdb = f"collect {NO_PORT} --plan plan.csv --db "
    col = cdb + "new.sqlite"
    add("collect-samples-0", col + " --samples 0", "--samples", PLAN)
    add("collect-samples-negative", col + " --samples -1", "--samples", PLAN)
    add("collect-samples-65", col + " --samples 65", "1..64", PLAN)
    add("collect-samples-text", col + " --samples x", "invalid int", PLAN)
    add("collect-timeout-70000", col + " --timeout-ms 70000", "65535", PLAN)
    add("collect-timeout-0", col + " --timeout-ms 0", "--timeout-ms", PLAN)
    add("collect-timeout-negative", col + " --timeout-ms -5", "--timeout-ms", PLAN)
    add("collect-plan-missing", col, "does not exist")
    add("collect-plan-seq-2e32", col, "4294967295", _plan("4294967296,grid,1,1"))
    add("collect-robot-unknown", col + " --robot bogus", "--robot", PLAN)
    add("collect-robot-no-world", col + " --robot sim://127.0.0.1:9", "no simulated world", PLAN)
    add("collect-robot-pose-missing", col + " --robot pose:gone.txt", "gone.txt", PLAN)
    add("collect-db-no-folder", cdb + "nodir/s.sqlite", "does not exist", PLAN)
    add("collect-db-folder", cdb + "sub", "folder", [*PLAN, SUB])
    add("collect-db-not-store", cdb + "survey.sqlite", "not a magfuse store", [*PLAN, *NOT_STORE])
    add("collect-db-corrupt", cdb + "survey.sqlite", "corrupt", [*PLAN, *CORRUPT])
    add("collect-survey-empty", col + " --survey ''", "survey", PLAN)
    add("collect-scenario-unknown", col + " --scenario nope", "nope", PLAN)
    add("collect-no-port", col, "cannot open serial port", PLAN)
    node = "collect --port {port} --plan plan.csv --db new.sqlite --no-progress --robot pose:-"
    add("collect-pose-inf", node, "finite", PLAN, stdin="inf,2\n", needs="board")
    add("collect-pose-nan", node, "finite", PLAN, stdin="nan,2\n", needs="board")
    add("collect-pose-huge", node, "finite", PLAN, stdin="1e400,2\n", needs="board")
    add("collect-pose-heading-inf", node, "finite", PLAN, stdin="1,2,inf\n", needs="board")
    add("collect-pose-text", node, "expected", PLAN, stdin="here\n", needs="board")
    add("collect-pose-four", node, "expected", PLAN, stdin="1,2,3,4\n", needs="board")
    add("collect-pose-ended", node, "ended after 0 poses", PLAN, stdin="", needs="board")
    add("collect-pose-heading-720", node, "-360..360", PLAN, stdin="1,2,720\n", needs="board")
    drv = f"collect {NO_PORT} --db new.sqlite --robot sim://127.0.0.1:9"
    two = [("d.csv", "t_s,x,y,heading_deg\n0,1,1,0\n1,2,1,0\n")]
    add("collect-drive-and-plan", drv + " --plan plan.csv --drive d.csv", "one of --plan", [*PLAN, *two])
    add("collect-drive-manual", f"collect {NO_PORT} --db new.sqlite --drive d.csv", "needs --robot", two)
    add("collect-drive-period-20", drv + " --drive d.csv --period-ms 20", "50..2000", two)
    add("collect-drive-cell-0", drv + " --drive d.csv --cell 0", "--cell", two)
    add("collect-drive-missing", drv + " --drive d.csv", "does not exist", [])
    add("collect-scan-floor-negative", col + " --scan --floor -1", "--floor", PLAN)
    add("collect-scan-floor-256", col + " --scan --floor 256", "0..255", PLAN)
    add("collect-scan-drive", drv + " --drive d.csv --scan", "stop-and-go", two)
    add("collect-floor-without-scan", col + " --floor 2", "takes --scan", PLAN)
    add("collect-scan-only-drive", drv + " --drive d.csv --scan-only", "stop-and-go", two)
    add("collect-scan-only-floor-256", col + " --scan-only --floor 256", "0..255", PLAN)
    add("collect-scan-floor-not-in-building", col + " --scan --floor 3 --scenario office-3f", "0..2", PLAN)
    add("collect-scan-only-floor-one-storey", col + " --scan-only --floor 1 --scenario room", "0..0", PLAN)
    add("collect-drive-no-scenario", drv + " --drive lawnmower", "needs --scenario", [])
    add("collect-drive-spacing-0", drv + " --drive lawnmower --scenario room --spacing 0", "--spacing", [])
    add(
        "collect-drive-box-off-floor",
        drv + " --drive lawnmower --scenario room --box 20,20,30,30",
        "outside",
        [],
    )
    add("collect-drive-box-three", drv + " --drive lawnmower --scenario room --box 1,2,3", "x0,y0,x1,y1", [])
    add("collect-drive-box-tiny", drv + " --drive lawnmower --scenario room --box 1,1,1.1,1.1", "widen", [])
    add("collect-drive-box-csv", drv + " --drive d.csv --box 0,0,1,1", "drive plan CSV", two)
    add("collect-plan-box", col + " --box 0,0,1,1", "with --plan", PLAN)
    add(
        "collect-drive-one-row",
        drv + " --drive d.csv",
        "at least two",
        [("d.csv", "t_s,x,y,heading_deg\n0,1,1,0\n")],
    )
    back = "t_s,x,y,heading_deg\n0,1,1,0\n1,2,1,0\n0.5,3,1,0\n"
    add("collect-drive-backwards", drv + " --drive d.csv", "increases", [("d.csv", back)])
    add("collect-drive-header", drv + " --drive d.csv", "header", [("d.csv", "t,x,y\n0,1,1\n1,2,1\n")])
    add(
        "collect-manual-closed",
        node.replace(" --robot pose:-", ""),
        "standard input closed",
        PLAN,
        needs="board",
    )
    resume = node.replace("new.sqlite", "survey.sqlite --survey s")  # s was begun with another plan
    add("collect-resume-other-plan", resume, "plan", [*PLAN, *STORE], stdin="0.3,0.3\n", needs="board")
    add("collect-rofs", cdb + "ro/new.sqlite", "read-only", PLAN, needs="rofs")
    add("collect-rofs-store", cdb + "ro/survey.sqlite", "read-only", [*PLAN, *RO_STORE], needs="rofs")

    # ----------------------------------------------------------------------------------- calibrate
    cal = f"calibrate {NO_PORT}"
    add("calibrate-samples-0", cal + " --samples 0", "--samples")
    add("calibrate-samples-negative", cal + " --samples -3", "--samples")
    add("calibrate-samples-70000", cal + " --samples 70000", "65535")
    add("calibrate-interval-negative", cal + " --interval-ms -1", "--interval-ms")
    add("calibrate-interval-70000", cal + " --interval-ms 70000", "65535")
    add("calibrate-field-nan", cal + " --field-ut nan", "field")
    add("calibrate-field-negative", cal + " --field-ut -5", "field")
    add("calibrate-field-inf", cal + " --field-ut inf", "field")
    add("calibrate-robot-pose", cal + " --robot pose:-", "--robot")
    add("calibrate-seed-negative", cal + " --seed -1", "--seed")
    add("calibrate-db-no-folder", cal + " --db nodir/s.sqlite", "does not exist")
    add("calibrate-db-not-store", cal + " --db survey.sqlite", "not a magfuse store", NOT_STORE)
    add("calibrate-db-corrupt", cal + " --db survey.sqlite", "corrupt", CORRUPT)
    add("calibrate-plot-no-folder", cal + " --plot nodir/c.png", "does not exist")
    add("calibrate-no-port", cal, "cannot open serial port")

    # -------------------------------------------------------------------------------------- import
    gen = "import --format generic --db "
    imp = gen + "new.sqlite --survey s"
    add("import-no-source", imp, "SOURCE")
    add("import-source-missing", imp + " gone.csv", "gone.csv")
    add("import-source-folder", imp + " sub", "folder", [("sub/keep", "x")])
    add("import-anchor-huge", imp + " in.csv", "anchor", _csv(header=f"seq,kind,x,y,rssi_{10**20},bx"))
    add(
        "import-anchor-300", imp + " in.csv", "0..255", _csv("0,grid,0,0,-50", header="seq,kind,x,y,rssi_300")
    )
    add("import-seq-1e23", imp + " in.csv", "seq", _csv(f"{10**23},grid,0,0,-50,20,1,40"))
    add("import-seq-2e63", imp + " in.csv", "seq", _csv(f"{2**63},grid,0,0,-50,20,1,40"))
    add("import-seq-negative", imp + " in.csv", "seq", _csv("-1,grid,0,0,-50,20,1,40"))
    add("import-seq-twice", imp + " in.csv", "already used", _csv(GOOD_ROW, GOOD_ROW))
    add("import-kind", imp + " in.csv", "neither grid nor test", _csv("0,wall,0,0,-50,20,1,40"))
    add("import-x-nan", imp + " in.csv", "finite", _csv("0,grid,nan,0,-50,20,1,40"))
    add("import-x-huge", imp + " in.csv", "finite", _csv("0,grid,1e400,0,-50,20,1,40"))
    add("import-rssi-huge", imp + " in.csv", "finite", _csv("0,grid,0,0,-1e999,20,1,40"))
    add("import-rssi-text", imp + " in.csv", "not a number", _csv("0,grid,0,0,loud,20,1,40"))
    add("import-bx-huge", imp + " in.csv", "finite", _csv("0,grid,0,0,-50,1e999,1,40"))
    add("import-heading-inf", imp + " in.csv", "finite", _csv("0,grid,0,0,inf,-50", header=HEAD + ",rssi_1"))
    add("import-empty", imp + " in.csv", "empty", [("in.csv", "")])
    add("import-header-only", imp + " in.csv", "no data rows", _csv())
    add("import-no-rssi", imp + " in.csv", "rssi_", _csv("0,grid,0,0", header="seq,kind,x,y"))
    add("import-no-x", imp + " in.csv", "'x'", _csv("0,grid,0,-50", header="seq,kind,y,rssi_1"))
    add(
        "import-column-twice",
        imp + " in.csv",
        "twice",
        _csv("0,grid,0,0,0,-50", header="seq,kind,x,y,y,rssi_1"),
    )
    add("import-row-short", imp + " in.csv", "cells", _csv("0,grid,0,0"))
    add(
        "import-partial-mag",
        imp + " in.csv",
        "bx, by, bz",
        _csv("0,grid,0,0,-50,1", header="seq,kind,x,y,rssi_1,bx"),
    )
    add("import-not-utf8", imp + " in.csv", "UTF-8", [("in.csv", b"seq,kind,x,y,rssi_1\n0,grid,0,0,\xff\n")])
    add("import-survey-empty", "import --format generic --db new.sqlite --survey '' survey.csv", "name", CSV)
    add("import-survey-taken", gen + "survey.sqlite --survey s survey.csv", "already holds", [*CSV, *STORE])
    add("import-db-folder", gen + "sub --survey s survey.csv", "folder", [*CSV, SUB])
    add("import-db-no-folder", gen + "nodir/s.sqlite --survey s survey.csv", "does not exist", CSV)
    add(
        "import-db-not-store",
        gen + "survey.sqlite --survey t survey.csv",
        "not a magfuse store",
        [*CSV, *NOT_STORE],
    )
    add("import-db-corrupt", gen + "survey.sqlite --survey t survey.csv", "corrupt", [*CSV, *CORRUPT])
    add("import-missing-nan", imp + " --missing nan survey.csv", "--missing", CSV)
    add("import-missing-inf", imp + " --missing inf survey.csv", "--missing", CSV)
    add("import-option-other-format", imp + " --every 2 survey.csv", "applies to", CSV)
    add(
        "import-format-unknown",
        "import --format xls --db s.sqlite --survey s survey.csv",
        "invalid choice",
        CSV,
    )
    ipin = "import --format ipin2016 --db new.sqlite --survey s --root nowhere"
    add("import-ipin-root-missing", ipin, "does not exist")
    add("import-ipin-missing-value", ipin + " --missing -100", "applies to")
    add("import-ipin-aps-0", ipin + " --aps 0", "--aps")
    add("import-ipin-aps-negative", ipin + " --aps -2", "--aps")
    add("import-ipin-ap-ids-text", ipin + " --ap-ids a,b", "--ap-ids")
    add("import-ipin-ap-ids-huge", ipin + " --ap-ids 99999999999999999999", "--ap-ids")
    rtt = "import --format rtt6 --db new.sqlite --survey s --root nowhere"
    add("import-rtt6-no-scenario", rtt, "--scenario")
    add("import-rtt6-every-0", rtt + " --scenario Laboratory --every 0", "--every")
    add("import-rtt6-every-negative", rtt + " --scenario Laboratory --every -1", "--every")
    add("import-rtt6-max-rows-0", rtt + " --scenario Laboratory --max-rows 0", "--max-rows")
    add("import-rtt6-tile-0", rtt + " --scenario Laboratory --tile 0", "--tile")
    add("import-rtt6-tile-nan", rtt + " --scenario Laboratory --tile nan", "--tile")
    add("import-rtt6-root-missing", rtt + " --scenario Laboratory", "does not exist")
    add("import-rofs", gen + "ro/new.sqlite --survey s survey.csv", "read-only", CSV, needs="rofs")
    add(
        "import-rofs-store",
        gen + "ro/survey.sqlite --survey t survey.csv",
        "read-only",
        [*CSV, *RO_STORE],
        needs="rofs",
    )

    # ---------------------------------------------------------------------------------- export-csv
    ecsv_to = "export-csv --db survey.sqlite --out "
    ecsv = ecsv_to + "out.csv"
    add("export-csv-db-missing", ecsv, "no store")
    add("export-csv-db-not-store", ecsv, "not a magfuse store", NOT_STORE)
    add("export-csv-db-empty-file", ecsv, "empty file", [("survey.sqlite", "")])
    add("export-csv-db-corrupt", ecsv, "corrupt", CORRUPT)
    add("export-csv-two-surveys", "export-csv --db two.sqlite --out out.csv", "choose one", TWO)
    add("export-csv-survey-unknown", ecsv + " --survey nope", "nope", STORE)
    add("export-csv-out-no-folder", ecsv_to + "nodir/o.csv", "does not exist", STORE)
    add("export-csv-out-folder", ecsv_to + "sub", "folder", [*STORE, SUB])
    add("export-csv-rofs-out", ecsv_to + "ro/o.csv", "read-only", STORE, needs="rofs")

    # --------------------------------------------------------------------------------------- train
    tr_to = "train --db survey.sqlite --hidden 2 --restarts 1 --out "
    tr = tr_to + "m.json"
    add("train-db-missing", tr, "no store")
    add("train-db-not-store", tr, "not a magfuse store", NOT_STORE)
    add("train-db-corrupt", tr, "corrupt", CORRUPT)
    add("train-two-surveys", "train --db two.sqlite --out m.json", "name one", TWO)
    add(
        "train-survey-too-small",
        tr.replace("survey.sqlite", "tiny.sqlite"),
        "too small",
        [("tiny.sqlite", fixture("tiny.sqlite"))],
    )
    add(
        "train-needs-mag",
        tr.replace("survey.sqlite", "nomag.sqlite"),
        "magnetometer",
        [("nomag.sqlite", fixture("nomag.sqlite"))],
    )
    add("train-survey-unknown", tr + " --survey nope", "nope", STORE)
    add("train-features", tr + " --features bogus", "bogus", STORE)
    add("train-method", tr + " --method bogus", "invalid choice", STORE)
    add("train-hidden-0", "train --db survey.sqlite --out m.json --hidden 0", "--hidden", STORE)
    add("train-hidden-reversed", "train --db survey.sqlite --out m.json --hidden 5-2", "--hidden", STORE)
    add("train-hidden-text", "train --db survey.sqlite --out m.json --hidden x", "--hidden", STORE)
    add("train-hidden-huge", "train --db survey.sqlite --out m.json --hidden 100000", "--hidden", STORE)
    add("train-restarts-0", "train --db survey.sqlite --out m.json --restarts 0", "--restarts", STORE)
    add("train-restarts-negative", "train --db survey.sqlite --out m.json --restarts -1", "--restarts", STORE)
    add("train-seed-negative", tr + " --seed -1", "seed", STORE)
    add("train-split", tr + " --split bogus", "bogus", STORE)
    add("train-split-blocks-0", tr + " --split blocks:0", "blocks", STORE)
    add("train-split-labels", tr + " --split split:A:B", "split", STORE)
    add("train-board", tr + " --board bogus", "bogus", STORE)
    add("train-out-no-folder", tr_to + "nodir/m.json", "does not exist", STORE)
    add("train-out-folder", tr_to + "sub", "folder", [*STORE, SUB])
    add(
        "train-rofs-out",
        tr_to.replace("survey", "ro/survey") + "ro/m.json",
        "read-only",
        RO_STORE,
        needs="rofs",
    )

    # ------------------------------------------------------------------------------------ evaluate
    ev = "evaluate --db survey.sqlite --hidden 2 --restarts 1"
    evm = ev + " --model model.json"
    add("evaluate-methods-nope", ev + " --methods nope", "nope", STORE)
    add("evaluate-methods-one-bad", ev + " --methods wknn,nope", "nope", STORE)
    add("evaluate-methods-empty", ev + " --methods ''", "unknown method", STORE)
    add("evaluate-features", ev + " --features bogus", "bogus", STORE)
    add("evaluate-features-empty", ev + " --features ''", "feature", STORE)
    add("evaluate-split", ev + " --split bogus", "bogus", STORE)
    add("evaluate-seed-negative", ev + " --seed -1", "seed", STORE)
    add("evaluate-restarts-0", "evaluate --db survey.sqlite --restarts 0", "--restarts", STORE)
    add(
        "evaluate-survey-too-small",
        "evaluate --db tiny.sqlite --methods wknn --split every-second",
        "too small",
        [("tiny.sqlite", fixture("tiny.sqlite"))],
    )
    add("evaluate-db-corrupt", ev, "corrupt", CORRUPT)
    add("evaluate-db-missing", ev, "no store")
    add("evaluate-model-missing", ev + " --model gone.json", "gone.json", STORE)
    add("evaluate-model-not-json", evm, "model.json", [*STORE, ("model.json", "{not json")])
    add("evaluate-model-no-model", evm, "model", [*STORE, *_bundle(_set("model", _DELETE))])
    add("evaluate-model-anchors", evm, "anchors", [*STORE, *_bundle(_set("anchor_ids", [7, 8]))])
    add("evaluate-out-file", ev + " --methods wknn --out taken", "taken", [*STORE, ("taken", "x")])
    evs = "evaluate --scans --db scans.sqlite --methods kelm"
    add("evaluate-scans-features", evs + " --scan-features bogus", "bogus", SCANS)
    add("evaluate-scans-features-empty", evs + " --scan-features ''", "unknown scan feature set", SCANS)
    add("evaluate-scans-features-anchor-set", evs + " --scan-features rssi", "rssi", SCANS)
    add("evaluate-scans-none-in-store", "evaluate --scans --db survey.sqlite", "no Wi-Fi scans", STORE)
    add("evaluate-scans-two-surveys", "evaluate --scans --db two.sqlite", "--survey", TWO)
    add("evaluate-scans-no-db", "evaluate --scans --methods kelm", "--db")
    add("evaluate-scans-source", "evaluate --scans bogus --db scans.sqlite", "invalid choice", SCANS)
    add("evaluate-scans-aps-0", evs + " --aps top:0", "at least 1", SCANS)
    add("evaluate-scans-aps-rule", evs + " --aps best:3", "pfi:K", SCANS)
    add("evaluate-scans-aps-k-over", evs + " --aps all,pfi:25", "1..24", SCANS)
    add("evaluate-scans-methods-nope", evs + " --methods nope", "nope", SCANS)
    add("evaluate-scans-model", evs + " --model model.json", "no --model", [*SCANS, *BUNDLE])
    add("evaluate-scans-out-file", evs + " --out taken", "taken", [*SCANS, ("taken", "x")])
    add("evaluate-aps-without-scans", ev + " --aps top:3", "add --scans", STORE)
    add("evaluate-scan-only-store", "evaluate --db scans.sqlite --methods kelm", "with --scans", SCANS)
    add("train-scan-only-store", "train --db scans.sqlite --features rssi --out m.json", "--scans", SCANS)
    add("train-scan-only-store-fused", "train --db scans.sqlite --out m.json", "Wi-Fi scans", SCANS)

    # -------------------------------------------------------------------------------------- report
    add("report-eval-empty", "report --eval --out r.md", "expected at least one")
    add("report-eval-missing", "report --eval gone --out r.md", "gone")
    add("report-eval-not-evaluation", "report --eval sub --out r.md", "table.txt", [("sub/keep", "x")])
    add(
        "report-out-no-folder", "report --eval ev --out nodir/r.md", "does not exist", [("ev/table.txt", "t")]
    )

    # -------------------------------------------------------------------------------------- export
    ex_to = "export --model model.json --format int8 --out "
    ex = ex_to + "m.mfq"
    add("export-model-missing", ex, "model.json")
    add("export-model-not-json", ex, "model.json", [("model.json", "{not json")])
    add("export-model-list", ex, "not a magfuse model bundle", [("model.json", "[1, 2]")])
    add("export-model-not-utf8", ex, "model.json", [("model.json", b"\xff\xfe{}")])
    add("export-version", ex, "version", _bundle(_set("version", 99)))
    add("export-no-model", ex, "model", _bundle(_set("model", _DELETE)))
    add("export-model-class", ex, "class", _bundle(_set("model.class", "Forest")))
    add("export-no-scaler", ex, "scaler", _bundle(_set("scaler", _DELETE)))
    add("export-scaler-shape", ex, "scaler", _bundle(_set("scaler.lo", [0.0])))
    add("export-scaler-text", ex, "scaler", _bundle(_set("scaler.hi", "wide")))
    add("export-cov-text", ex, "error_cov_m2", _bundle(_set("report.error_cov_m2", ["a", "b", "c"])))
    add("export-cov-short", ex, "error_cov_m2", _bundle(_set("report.error_cov_m2", [0.1])))
    add("export-no-report", ex, "report", _bundle(_set("report", _DELETE)))
    add("export-anchor-300", ex, "0..255", _bundle(_set("anchor_ids", [1, 300])))
    add("export-anchor-text", ex, "anchor", _bundle(_set("anchor_ids", "12")))
    add("export-anchor-count", ex, "anchor", _bundle(_set("anchor_ids", [1, 2, 3])))
    add("export-feature-set", ex, "feature", _bundle(_set("feature_set", "bogus")))
    add("export-floor-text", ex, "floor_dbm", _bundle(_set("floor_dbm", "x")))
    add("export-floor-nan", ex, "floor_dbm", _bundle(_set("floor_dbm", float("nan"))))
    add("export-w1-shape", ex, "weights", _bundle(lambda b: b["model"].update(W1=[[1.0]])))
    add("export-w1-nan", ex, "finite", _bundle(_weight(float("nan"))))
    add("export-onnx-w1-inf", ex.replace("int8", "onnx"), "finite", _bundle(_weight(float("inf"))))
    add("export-format", "export --model model.json --format tflite --out m.x", "invalid choice", BUNDLE)
    add("export-board", ex + " --board bogus", "invalid choice", BUNDLE)
    add("export-out-no-folder", ex_to + "nodir/m.mfq", "does not exist", BUNDLE)
    add("export-out-folder", ex_to + "sub", "folder", [*BUNDLE, SUB])
    add("export-rofs-out", ex_to + "ro/m.mfq", "read-only", BUNDLE, needs="rofs")

    # -------------------------------------------------------------------------------- upload-model
    up = f"upload-model {NO_PORT} --model model.mfq"
    add("upload-rate-1e6", up + " --rate 1e6", "--rate", MFQ)
    add("upload-rate-negative", up + " --rate -1", "--rate", MFQ)
    add("upload-rate-nan", up + " --rate nan", "--rate", MFQ)
    add("upload-rate-inf", up + " --rate inf", "--rate", MFQ)
    add("upload-rate-tiny", up + " --rate 0.01", "--rate", MFQ)
    add("upload-rate-text", up + " --rate fast", "invalid float", MFQ)
    add("upload-model-missing", up, "model.mfq")
    add("upload-model-garbage", up, "model.mfq", [("model.mfq", b"\x00garbage" * 10)])
    add("upload-model-bundle", f"upload-model {NO_PORT} --model model.json", "model.json", BUNDLE)
    add("upload-model-truncated", up, "model.mfq", [("model.mfq", lambda fx: fx.bytes("model.mfq")[:-9])])
    add("upload-no-port", up, "cannot open serial port", MFQ)
    # the room's node hears anchors 1..5; this model is for anchors 1 and 2: the board refuses it, keeps none
    add("upload-other-anchors", "upload-model --port {port} --model model.mfq", "refused", MFQ, needs="board")

    # ------------------------------------------------------------------------------------- monitor
    mon = "monitor --port {port} --timeout 0.5"  # the peer sends 0.05 s after its HELLO
    add("monitor-position-short", mon, "malformed POSITION", needs="peer", frames=_position(b"\x01" * 10))
    add("monitor-position-empty", mon, "malformed POSITION", needs="peer", frames=_position(b""))
    add("monitor-position-long", mon, "malformed POSITION", needs="peer", frames=_position(b"\x02" * 80))
    add("monitor-no-model", mon, "is a model uploaded", needs="board")
    add("monitor-count-negative", f"monitor {NO_PORT} --count -1", "--count")
    add("monitor-timeout-0", f"monitor {NO_PORT} --timeout 0", "--timeout")
    add("monitor-timeout-nan", f"monitor {NO_PORT} --timeout nan", "--timeout")
    add("monitor-timeout-inf", f"monitor {NO_PORT} --timeout inf", "--timeout")
    add("monitor-plot-no-folder", f"monitor {NO_PORT} --plot nodir/t.png", "does not exist")
    add("monitor-scenario-unknown", f"monitor {NO_PORT} --plot t.png --scenario nope", "nope")
    add("monitor-no-port", f"monitor {NO_PORT}", "cannot open serial port")

    # --------------------------------------------------------------------------------- board, sim
    add("board-no-action", "board", "required")
    inst = "board install --port /dev/nonexistent --role anchor --id 1 --config "
    add("board-flash-chip", "board flash --port /dev/nonexistent --image x.bin --chip z80", "invalid choice")
    add("board-flash-image-missing", "board flash --port /dev/nonexistent --image gone.bin", "gone.bin")
    add("board-install-role", "board install --role hub --id 1", "invalid choice")
    add("board-install-id-text", "board install --role anchor --id one", "invalid int")
    add("board-install-config-missing", inst + "gone.json", "gone.json")
    add("board-install-config-bad", inst + "c.json", "c.json", [("c.json", "{")])
    add("map-no-verb", "map", "required")
    add("map-unknown-verb", "map fly", "invalid choice")
    drive = "map bin --db s.sqlite --survey m --from-sim room"
    add("map-bin-cell-0", drive + " --cell 0", "--cell")
    add("map-bin-spacing-negative", drive + " --spacing -1", "--spacing")
    add("map-bin-duration-0", drive + " --duration 0", "--duration")
    add("map-bin-speed-inf", drive + " --speed inf", "--speed")
    add("map-bin-drive-missing", "map bin --db s.sqlite --survey m --drive gone.csv", "gone.csv")
    check = "map check --db s.sqlite --survey m --from-sim lab"
    add("map-check-drift-db-0", check + " --drift-db 0", "--drift-db")
    add("map-check-pattern", check + " --pattern zigzag", "invalid choice")
    add("serve-run-model-missing", "serve run --site lab --password-file pw --model gone.json", "gone.json")
    add("serve-broker-site-empty", "serve broker-config --site '' --nodes x --out b", "site")
    add("serve-no-verb", "serve", "required")
    add("serve-unknown-verb", "serve fly", "invalid choice")
    add("board-install-id-300", "board install --port /dev/nonexistent --role anchor --id 300", "1..254")
    add("board-install-id-0", "board install --port /dev/nonexistent --role mobile --id 0", "1..254")
    add("sim-no-verb", "sim", "required")
    add("sim-render-seed-negative", "sim render --scenario room --out o --seed -1", "--seed")
    add("sim-board-id-300", "sim board --scenario room --id 300", "1..254")
    add("sim-board-seed-huge", f"sim board --scenario room --seed {2**40}", "--seed")
    add("sim-render-scenario", "sim render --scenario nope --out o", "nope")
    add("sim-board-scenario", "sim board --scenario nope", "nope")
    add("sim-board-role", "sim board --scenario room --role hub", "invalid choice")
    add("sim-board-floor-3", "sim board --scenario office-3f --floor 3", "0..2")
    add("sim-board-floor-one-storey", "sim board --scenario room --floor 1", "0..0")
    add("sim-tracks-walks-0", "sim-tracks --scenario room --walks 0 --out t.csv", "--walks")
    add("sim-tracks-speed", "sim-tracks --scenario room --speed 9 --out t.csv", "--speed")
    add("sim-tracks-odometry", "sim-tracks --scenario room --odometry 2% --out t.csv", "--odometry")
    add("train-compass-no-tracks", "train --db s.sqlite --compass --out m.json", "--tracks")

    # ---------------------------------------------------------------------------------------- demo
    add("demo-seed-negative", "demo --out o --seed -1", "--seed")
    add("demo-scenario", "demo --scenario nope --out o", "nope")
    add("demo-limit-text", "demo --out o --limit many", "invalid int")
    return c


CASES: list[Case] = _cases()


def bench_rows(row) -> list:
    """The table run once, as tools/bench_robustness.py prints it: row(section, measure, value, control).

    The control is the same measure over the valid command lines the fixtures are made with
    (bad_input_runner.FIXTURE_STEPS, run in the same process just before): a valid input is accepted."""
    import time

    fx = Fixtures()
    try:
        fx.build()
        control = tally([(Case(argv, argv, ""), out) for argv, out in fx.steps])
        t0 = time.perf_counter()
        t = tally(run_table(CASES, fx))
        seconds = time.perf_counter() - t0
    finally:
        fx.close()
    skipped = len(CASES) - t["cases"]
    rows = [
        row("bad inputs", "command lines run", t["cases"], control["cases"]),
        row("bad inputs", "clear errors (exit 2, one line, nothing written)", t["clear"], control["clear"]),
        row("bad inputs", "tracebacks", t["tracebacks"], control["tracebacks"]),
        row("bad inputs", "accepted (exit 0)", t["accepted"], control["accepted"]),
        row("bad inputs", "other exit statuses", t["other status"], control["other status"]),
        row("bad inputs", "cases that created or changed a file", t["written"], None),
        row("bad inputs", "clear errors not naming the problem", t["message"], None),
        row("bad inputs", "seconds for the table", round(seconds, 1), None),
    ]
    if skipped:
        rows.append(row("bad inputs", f"not run ({rofs_available()})", skipped, None))
    return rows
