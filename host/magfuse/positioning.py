"""`magfuse upload-model` and `magfuse monitor`: put a model on a running mobile node, watch its positions.

    magfuse export --model model.json --format int8 --out model.mfq
    magfuse upload-model --port /dev/ttyUSB0 --model model.mfq --rate 2
    magfuse monitor --port /dev/ttyUSB0 [--plot positions.png --scenario lab]

The artifact travels over the board's own link (COMMAND MODEL_BEGIN / MODEL_CHUNK / MODEL_COMMIT,
docs/protocol.md), so a running node takes a new model without a reflash or a REPL. upload-model first
refuses, sending nothing, an artifact the board would refuse (mlpq.validate: the firmware's own checks, and
the board profile's model budget). The board checks the artifact again (CRC, version, the same validation,
its anchors, its magnetometer) before it replaces the model it runs; a refused one leaves the previous
model running, and the board's reason is printed. (Putting the firmware itself on a
board is `magfuse board install`, magfuse.board.)
"""

from __future__ import annotations

import argparse
import sys
import time
from binascii import crc32
from pathlib import Path

from magfuse import checks
from magfuse.errors import UserError
from magfuse.fw import boardprofile, mlpq, wire, wirepos, wireposhost
from magfuse.link import BoardLink, NoAnswer

MIN_RATE_HZ = 0.1  # POSITION_MODE's rate is a u16 in 0.1 Hz (docs/protocol.md)
MAX_RATE_HZ = 1000.0  # the node's fix period, 10000 // rate_dhz ms, stays at least 1 ms
RESEND_S = 2.0  # a chunk whose ACK has not come by then is sent again (the board acks a repeat too)
TRIES = 3


def chunk_size(profile: dict) -> int:
    """The largest MODEL_CHUNK whose whole frame fits the board's UART receive buffer (flow control).

    One chunk is on the line at a time (the next is sent when the board has acked this one), so the board
    never holds more than one frame of upload, whatever it is busy with meanwhile."""
    budget = profile["uart_rx_bytes"]

    def frame(n: int) -> int:
        data = wireposhost.pack_command(
            wirepos.CMD_MODEL_CHUNK, {"offset": 0xFFFFFFFF, "data": b"\xff" * n}
        )  # COBS worst case
        return len(wire.encode(wire.COMMAND, 0xFFFF, {"cmd": wirepos.CMD_MODEL_CHUNK, "data": data}))

    n = min(wirepos.MAX_CHUNK, budget)
    while n > 1 and frame(n) > budget:
        n -= 1
    return n


def runnable(data: bytes, name: str = "the model", board: str = boardprofile.DEFAULT) -> mlpq.Model:
    """The artifact's model, if the board would take it and could run it (mlpq.validate: the firmware's own
    checks, and the board profile's model budget); UserError with its one sentence otherwise."""
    try:
        model = mlpq.Model(data)
        mlpq.validate(model, boardprofile.get(board))
    except ValueError as exc:
        raise UserError(f"{name} not sent: {exc}") from None
    return model


def upload_model(
    link: BoardLink,
    data: bytes,
    timeout_s: float = 10.0,
    board: str = boardprofile.DEFAULT,
    chunk=None,
    validate: bool = True,
) -> dict:
    """Send an artifact in chunks the board's UART can hold, one at a time (each acked before the next);
    MODEL_COMMIT is answered with ACK or ERROR. A chunk not acked within RESEND_S is sent again (TRIES in
    all). Nothing is sent of an artifact the board would refuse (runnable: UserError). `chunk` overrides
    the size, validate=False sends any bytes (tests of the board's own refusals only). Returns {"chunks",
    "resent", "chunk_bytes"}."""
    if validate:
        runnable(data, board=board)
    size = chunk or chunk_size(boardprofile.get(board))
    stats = {"chunks": 0, "resent": 0, "chunk_bytes": size}

    def ask(msg, resend: bool):
        for attempt in range(TRIES if resend else 1):
            stats["resent"] += attempt > 0
            try:
                link.request(msg, RESEND_S if resend else timeout_s, what="the model")
                return
            except NoAnswer:
                pass
        raise UserError(f"no answer from the board on {link.port_name} within {timeout_s:.0f} s")

    def command(cmd, args):
        return {"cmd": cmd, "data": wireposhost.pack_command(cmd, args)}

    ask(command(wirepos.CMD_MODEL_BEGIN, {"size": len(data), "crc": crc32(data) & 0xFFFFFFFF}), False)
    for off in range(0, len(data), size):
        ask(command(wirepos.CMD_MODEL_CHUNK, {"offset": off, "data": data[off : off + size]}), True)
        stats["chunks"] += 1
    ask(command(wirepos.CMD_MODEL_COMMIT, {}), False)
    return stats


def position_mode(
    link: BoardLink, rate_hz: float, text: bool = True, fingerprints: bool = False, filter: bool = False
) -> None:
    """POSITION_MODE: fixes at rate_hz (0 stops), $MFPOS lines with text, each fix's FINGERPRINT first with
    fingerprints, each fix through the model's tracking filter with filter (FLAG_FILTERED positions)."""
    args = {"rate_dhz": round(rate_hz * 10), "text": text, "fingerprints": fingerprints, "filter": filter}
    data = wireposhost.pack_command(wirepos.CMD_POSITION_MODE, args)
    # request: the ACK of this command (command(..., wire.ACK) would take any ACK, one of an earlier one too)
    link.request({"cmd": wirepos.CMD_POSITION_MODE, "data": data}, 5.0, what="positioning")


def send_odometry(
    link: BoardLink, dx_m: float, dy_m: float, dtheta_rad: float = 0.0, age_ms: int = 0
) -> None:
    """SET_ODOMETRY: the robot's displacement since its previous one, in the plan frame (dx, dy metres; its
    heading change dtheta, anticlockwise), measured age_ms before now; the node sums them until its next
    fix, which its filter moves by (docs/protocol.md, "Positions"). Acked; UserError for a refusal."""
    args = {"dx_m": dx_m, "dy_m": dy_m, "dtheta_rad": dtheta_rad, "age_ms": age_ms}
    try:
        data = wireposhost.pack_command(wirepos.CMD_SET_ODOMETRY, args)
    except ValueError as exc:
        raise UserError(f"odometry not sent: {exc}") from None
    link.request({"cmd": wirepos.CMD_SET_ODOMETRY, "data": data}, 5.0, what="odometry")


def positions(link: BoardLink, timeout_s: float, skipped: list | None = None):
    """Yield POSITION messages as they arrive, until timeout_s passes without one. A CRC-valid POSITION
    whose payload is not one (another length) is skipped, as a corrupt frame is, and appended to skipped."""
    while True:
        got = False
        for mtype, _seq, msg in link.messages(timeout_s):
            if mtype == wire.POSITION:
                try:
                    p = wireposhost.unpack_position(msg)
                except ValueError as exc:
                    if skipped is not None:
                        skipped.append(str(exc))
                    continue
                got = True
                yield p
                break
        if not got:
            return


def register(sub) -> None:
    p = sub.add_parser(
        "upload-model",
        help="send an int8 model to a running mobile node and start positioning",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse upload-model --port /dev/ttyUSB0 --model model.mfq --rate 2",
    )
    p.add_argument("--port", required=True)
    p.add_argument(
        "--model", required=True, type=Path, help="an int8 artifact (magfuse export --format int8)"
    )
    p.add_argument("--rate", type=float, default=2.0, help="POSITION frames per second (default 2; 0 stops)")
    p.add_argument("--no-text", action="store_true", help="no $MFPOS line on the robot UART")
    p.add_argument(
        "--filter", action="store_true", help="track: each fix through the model's filter (FLAG_FILTERED)"
    )
    p.set_defaults(func=_upload)

    p = sub.add_parser(
        "monitor",
        help="print the positions a mobile node reports",
        formatter_class=argparse.RawDescriptionHelpFormatter,
        epilog="Example:\n  magfuse monitor --port /dev/ttyUSB0 --count 20 --plot track.png --scenario lab",
    )
    p.add_argument("--port", required=True)
    p.add_argument(
        "--count", type=int, default=0, help="stop after this many positions (default: until Ctrl-C)"
    )
    p.add_argument("--timeout", type=float, default=5.0, help="give up after this many seconds without one")
    p.add_argument("--plot", type=Path, help="draw the positions on the floor plan into this PNG")
    p.add_argument("--scenario", help="floor plan for --plot (room, lab or a .toml)")
    p.set_defaults(func=_monitor)


def _upload(args) -> int:
    if args.rate != 0:
        checks.finite("--rate", args.rate, MIN_RATE_HZ, MAX_RATE_HZ, " Hz (or 0 to stop)")
    try:
        data = args.model.read_bytes()
    except OSError as exc:
        raise UserError(f"cannot read {args.model}: {exc.strerror or exc}") from None
    model = runnable(data, str(args.model))  # before the port is opened
    with BoardLink(args.port) as link:
        hello = link.hello()
        t0 = time.monotonic()
        upload_model(link, data)
        position_mode(link, args.rate, not args.no_text, filter=args.filter)
    print(
        f"uploaded {args.model} ({len(data)} bytes, {model.feature_set}, {model.h} hidden, {model.c} outputs) to board "
        f"{hello['board_id']} in {time.monotonic() - t0:.1f} s; positions at {args.rate:g} Hz"
    )
    return 0


# How monitor prints a POSITION's flags (the bits are named in magfuse.fw.wirepos, docs/protocol.md).
_FLAG_NAMES = (
    (wirepos.FLAG_ANCHOR_MISSING, "anchors-missing"),
    (wirepos.FLAG_NO_MAG, "no-mag"),
    (wirepos.FLAG_HEADING_STALE, "heading-stale"),
    (wirepos.FLAG_WINDOW_FILLING, "window-filling"),
)


def _monitor(args) -> int:
    checks.whole("--count", args.count, 0)
    checks.positive("--timeout", args.timeout, " seconds")
    if args.plot:
        checks.output_file(args.plot, "--plot")
        if args.scenario:
            from magfuse.sim.scenario import load_scenario

            load_scenario(args.scenario)  # refused now, not after the positions
    track, skipped = [], []
    with BoardLink(args.port) as link:
        link.hello()
        try:
            for p in positions(link, args.timeout, skipped):
                track.append(p)
                flags = ",".join(name for bit, name in _FLAG_NAMES if p["flags"] & bit) or "ok"
                print(
                    f"#{p['seq']:5d} t={p['t_ms'] / 1000:8.2f} s  x={p['x_m']:7.3f} m  y={p['y_m']:7.3f} m  "
                    f"sd={p['cov'][0] ** 0.5:5.2f}/{p['cov'][2] ** 0.5:5.2f} m  {flags}",
                    flush=True,
                )
                if args.count and len(track) >= args.count:
                    break
        except KeyboardInterrupt:
            pass
    bad = f" ({len(skipped)} malformed POSITION frames skipped: {skipped[0]})" if skipped else ""
    if not track:
        raise UserError(f"no POSITION from {args.port} within {args.timeout:g} s{bad}: is a model uploaded?")
    if skipped:
        print(f"note: {len(skipped)} malformed POSITION frames skipped ({skipped[0]})", file=sys.stderr)
    if args.plot:
        _plot(track, args.plot, args.scenario)
        print(f"wrote {args.plot}")
    return 0


def _plot(track, path: Path, scenario) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from magfuse.plots import draw_plan, draw_track

    fig, ax = plt.subplots(figsize=(7, 5))
    if scenario:
        from magfuse.sim.scenario import load_scenario

        draw_plan(ax, load_scenario(scenario), label=False)
    # The node's single-shot fixes as dots, its filtered ones (FLAG_FILTERED) as a track with the filter's
    # 2-sigma covariance ellipses.
    filt = [p for p in track if p["flags"] & wirepos.FLAG_FILTERED]
    raw = [p for p in track if not p["flags"] & wirepos.FLAG_FILTERED]

    def xy(ps):
        return np.array([(p["x_m"], p["y_m"]) for p in ps], dtype=float).reshape(-1, 2)

    draw_track(ax, xy(raw), xy(filt), np.array([p["cov"] for p in filt], dtype=float).reshape(-1, 3))
    ax.set_title(f"{len(track)} positions reported by the mobile node ({len(filt)} filtered)")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
