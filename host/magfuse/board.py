"""`magfuse board flash` puts MicroPython on an ESP32; `magfuse board install` puts our firmware on it.

    magfuse board flash --port /dev/ttyUSB0 --image ESP32_GENERIC-20260101-v1.29.0.bin
    magfuse board install --port /dev/ttyUSB0 --role anchor --id 1

Flashing follows MicroPython's ports/esp32 deploy instructions in esptool v5 spelling: `erase-flash`,
then `write-flash 0x1000 IMAGE` (0x0 on the ESP32-S3), after `image-info` has confirmed the file is a
firmware image for that chip. Installing compiles every firmware module except main.py and boot.py with
`mpy-cross -march=xtensawin` into a build directory, writes board.json (checked by firmware/lib/boardcfg.py,
the same file the board reads), and copies it all in one `mpremote` session, main.py last, then resets
the board so main.py starts. Only board code goes: main.py, boot.py, anchor.py, mobile.py, lib/*.py but the
host-only modules (HOST_ONLY), and hal/esp32.py (plus hal/__init__.py); never the simulated HAL, fakes or
tests. docs/flashing.md has more.

`--no-reset` is for a simulated board (the MicroPython unix port behind magfuse.sim.serialbridge): it
connects with mpremote's `resume`, so no soft reset happens first, and skips the reset at the end, because
the unix port exits on a soft reset instead of rebooting (embedded-harness notes, section 3).

A running node is first asked to leave for the REPL (magfuse.redeploy.to_repl: it ignores mpremote's
Ctrl-C), and `board flash` copies the board's calib.json, model.mfq and settings off before erasing and
back after, unless `--erase` (magfuse.redeploy.files_kept).

When no board answers, the esptool and mpremote failures are turned into one sentence naming the port.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
import tempfile
import time
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from magfuse import boardtools
from magfuse.errors import UserError
from magfuse.fw import beacon, boardcfg

# Flash offset of MicroPython's combined image (bootloader + partition table + app), per chip, from
# micropython ports/esp32/boards/deploy.md (ESP32_GENERIC/board.json) and deploy_s3.md.
FLASH_OFFSETS = {"esp32": 0x1000, "esp32s3": 0x0}
# Where the ESP-IDF partition table sits in flash (CONFIG_PARTITION_TABLE_OFFSET's default, which
# MicroPython's images use); its entries start with the magic bytes AA 50.
_PARTITION_TABLE = 0x8000
_PARTITION_MAGIC = b"\xaa\x50"

FIRST_BOOT_S = 2.0  # wait after flashing, before anything talks to the board

MPY_ARCH = "xtensawin"  # the ESP32's LX6 (mpy-cross -march); bytecode-only .mpy also loads on the unix port

# Module names the board already has (built in or frozen into the ESP32 firmware). A lib/*.py or top-level
# module with one of these names would shadow it (machine, time: extensible built-ins) or be shadowed.
_BOARD_MODULES = frozenset(
    "machine network espnow aioespnow esp esp32 micropython time os sys gc json struct array binascii select "
    "io errno collections random re hashlib heapq socket ssl tls asyncio math cmath uctypes framebuf vfs "
    "deflate btree cryptolib bluetooth neopixel onewire ds18x20 dht webrepl ntptime upysh mip requests "
    "inisetup flashbdev _boot".split()
)
_TOP_SOURCE = ("boot.py", "main.py")  # MicroPython runs only these two as source, boot.py first
# Modules of firmware/lib that no board module imports, left off the board: the host's halves of the wire
# codec (wirehost, wireposhost), the heap arithmetic of a model (mlpqsize) and of its tracking filter
# (trackheap), and the board profiles (which the simulated hardware layer reads).
# On a stock image every imported module's bytecode is heap; these would only take flash, and nothing may
# come to import them there (tests/test_board_modules.py checks both; docs/board-profiles.md).
HOST_ONLY = frozenset(("boardprofile", "mlpqsize", "trackheap", "wirehost", "wireposhost"))


@dataclass(frozen=True)
class BoardFile:
    """One file for the board: its source in the firmware tree and its path on the board (relative)."""

    source: Path
    remote: str
    compile: bool


# ---------------------------------------------------------------------------------------------- flash


def check_image(image: Path, chip: str = "esp32") -> str:
    """Refuse anything but a whole MicroPython firmware image for `chip`; returns esptool image-info's text."""
    image = Path(image)
    if not image.is_file():
        raise UserError(f"the firmware image {image} does not exist")
    boardtools.require("esptool", "esptool")
    rc, out = boardtools.run([sys.executable, "-m", "esptool", "image-info", str(image)], echo=False)
    if rc != 0:
        raise UserError(
            f"{image} is not an ESP32 firmware image (esptool image-info: {boardtools.fatal_line(out)})"
        )
    m = re.search(r"Detected image type: (\S+)", out)
    found = m.group(1) if m else "unknown"
    if found.replace("-", "").lower() != chip:
        raise UserError(f"{image} is a firmware image for {found}, not for {chip} (see --chip)")
    data = image.read_bytes()
    at = _PARTITION_TABLE - FLASH_OFFSETS[chip]
    if data[at : at + 2] != _PARTITION_MAGIC:
        raise UserError(
            f"{image} is an {found} image but not a whole MicroPython firmware (no partition table at flash "
            f"{_PARTITION_TABLE:#x}); download the .bin from micropython.org/download/ESP32_GENERIC"
        )
    return out


def _esptool(
    port: str, chip: str, command: list[str], baud: int | None, connect_attempts: int | None
) -> None:
    argv = [sys.executable, "-m", "esptool", "--chip", chip, "--port", port]
    if baud:
        argv += ["--baud", str(baud)]
    if connect_attempts is not None:
        argv += ["--connect-attempts", str(connect_attempts)]
    rc, out = boardtools.run(argv + command)
    if rc != 0:
        raise UserError(boardtools.esptool_failure(port, out, command[0]))


def flash(
    port: str,
    image: Path,
    chip: str = "esp32",
    baud: int = 460800,
    connect_attempts: int | None = None,
    erase: bool = True,
) -> None:
    """Erase the flash of the ESP32 on `port` and write MicroPython `image` at the chip's offset."""
    if chip not in FLASH_OFFSETS:
        raise UserError(f"unknown chip {chip}: choose one of {', '.join(FLASH_OFFSETS)}")
    check_image(image, chip)
    if erase:  # also wipes the filesystem, so a following install starts from a clean board
        _esptool(port, chip, ["erase-flash"], None, connect_attempts)
    _esptool(port, chip, ["write-flash", f"{FLASH_OFFSETS[chip]:#x}", str(image)], baud, connect_attempts)
    # esptool hard-resets the chip after writing. On this first boot MicroPython's _boot.py finds no
    # filesystem and formats one; an install's Ctrl-C arriving meanwhile would interrupt that.
    time.sleep(FIRST_BOOT_S)


# ---------------------------------------------------------------------------------------------- install


def default_firmware_dir() -> Path:
    """The firmware tree the magfuse package carries (package magfuse.firmware: firmware/ in a checkout)."""
    tree = Path(str(resources.files("magfuse.firmware")))
    if not (tree / "main.py").is_file():
        raise UserError(f"no firmware tree with a main.py in {tree}; pass --firmware DIR")
    return tree


def board_files(firmware: Path) -> tuple[list[BoardFile], list[Path]]:
    """What goes on a board from the tree `firmware`, in copy order (main.py last), and what is left out."""
    firmware = Path(firmware)
    if not (firmware / "main.py").is_file():
        raise UserError(f"{firmware / 'main.py'} does not exist, so nothing would run on the board")
    files = [
        BoardFile(p, f"lib/{p.stem}.mpy", True)
        for p in sorted((firmware / "lib").glob("*.py"))
        if p.name != "__init__.py" and p.stem not in HOST_ONLY
    ]  # lib/__init__.py only makes firmware/lib the host's magfuse.fw
    files += [
        BoardFile(firmware / "hal" / n, f"hal/{Path(n).stem}.mpy", True)
        for n in ("__init__.py", "esp32.py")
        if (firmware / "hal" / n).is_file()
    ]
    files += [
        BoardFile(p, f"{p.stem}.mpy", True)
        for p in sorted(firmware.glob("*.py"))
        if p.name not in (*_TOP_SOURCE, "__init__.py")
    ]  # every other module at the root (anchor, mobile, positioning, ...), compiled, next to main.py
    files += [BoardFile(firmware / n, n, False) for n in _TOP_SOURCE if (firmware / n).is_file()]
    for f in files:
        if not f.remote.startswith("hal/") and Path(f.remote).stem in _BOARD_MODULES:
            raise UserError(
                f"{f.source} has the name of the board's own {Path(f.remote).stem} module, "
                "which it would shadow or be shadowed by; rename it"
            )
    chosen = {f.source.resolve() for f in files}
    left = sorted(
        p
        for p in firmware.rglob("*.py")
        if p.resolve() not in chosen and "__pycache__" not in p.parts and p != firmware / "__init__.py"
    )  # the tree's own __init__.py only makes it the host's package magfuse.firmware
    return files, left


def board_config(role: str, board_id: int, extra: Path | None = None, hal: str | None = None) -> dict:
    """board.json's content: the `extra` JSON file's keys, then the command line's, validated by boardcfg."""
    raw: dict = {"schema": boardcfg.SCHEMA}
    where = "board config"
    if extra is not None:
        where = str(extra)
        try:
            given = json.loads(Path(extra).read_text())
        except OSError as exc:
            raise UserError(f"cannot read the board config {extra}: {exc.strerror}") from exc
        except ValueError as exc:
            raise UserError(f"{extra} is not valid JSON: {exc}") from exc
        if not isinstance(given, dict):
            raise UserError(f"{extra} must hold a JSON object of board.json keys")
        raw.update(given)
    raw["role"], raw["id"] = role, board_id
    if hal is not None:
        raw["hal"] = hal
    try:
        return boardcfg.validate(raw)
    except ValueError as exc:
        raise UserError(f"{where}: {exc}") from exc


def build(firmware: Path, out: Path, cfg: dict) -> list[BoardFile]:
    """Compile the board's modules into `out` (mirroring the board's layout) and write board.json there.

    Returns the files as they are in `out`, in copy order: compiled modules, board.json, boot.py, main.py.
    """
    boardtools.require("mpy_cross", "mpy-cross")
    files, _ = board_files(firmware)
    out = Path(out)
    built = []
    for f in files:
        dest = out / f.remote
        dest.parent.mkdir(parents=True, exist_ok=True)
        if f.compile:
            # -s names the source as the board sees it, so tracebacks read "lib/wire.py", line N.
            source_name = str(Path(f.remote).with_suffix(".py"))
            rc, msg = boardtools.run(
                [
                    sys.executable,
                    "-m",
                    "mpy_cross",
                    f"-march={MPY_ARCH}",
                    "-s",
                    source_name,
                    "-o",
                    str(dest),
                    str(f.source),
                ],
                echo=False,
            )
            if rc != 0:
                line = re.search(r"line (\d+)", msg)
                where = f" line {line.group(1)}" if line else ""
                raise UserError(
                    f"{f.source}{where} does not compile for the ESP32: {boardtools.last_line(msg)}"
                )
        else:
            dest.write_bytes(f.source.read_bytes())
        built.append(BoardFile(dest, f.remote, f.compile))
    (out / boardcfg.PATH).write_text(boardcfg.dumps(cfg))
    cfg_file = BoardFile(out / boardcfg.PATH, boardcfg.PATH, False)
    n_compiled = sum(f.compile for f in built)
    return built[:n_compiled] + [cfg_file] + built[n_compiled:]


def _prepare_script(files: list[BoardFile]) -> str:
    """Board-side code run before copying: make lib/ and hal/, and delete any stale twin of a new file.

    MicroPython imports foo.py before foo.mpy, so an old source copy would hide the new compiled module.
    Paths are relative: "/" on a booted ESP32, the unix port's working directory on a simulated board.
    """
    dirs = sorted({str(Path(f.remote).parent) for f in files} - {"."})
    twins = sorted(
        str(Path(f.remote).with_suffix(".py" if f.compile else ".mpy"))
        for f in files
        if f.remote != boardcfg.PATH
    )
    return (
        "import os\n"
        f"for d in {dirs!r}:\n"
        "    try:\n        os.mkdir(d)\n    except OSError:\n        pass\n"
        f"for p in {twins!r}:\n"
        "    try:\n        os.remove(p)\n    except OSError:\n        pass\n"
    )


def copy_to_board(port: str, files: list[BoardFile], reset: bool = True) -> None:
    """Copy built `files` to the board on `port` in one mpremote session, then reset it unless told not to."""
    boardtools.require("mpremote", "mpremote")
    argv = [sys.executable, "-m", "mpremote", "connect", port]
    if not reset:
        argv.append("resume")
    argv += ["exec", _prepare_script(files)]
    for f in files:
        argv += ["+", "cp", str(f.source), ":" + f.remote]
    if reset:
        # mpremote's soft-reset stays in the raw REPL, which skips main.py; machine.reset() runs boot.py and
        # main.py, as after power-on.
        argv += ["+", "reset"]
    rc, out = boardtools.run(argv)
    if rc != 0:
        raise UserError(boardtools.mpremote_failure(port, out))


def install(
    port: str | None, cfg: dict, firmware: Path, build_dir: Path | None = None, reset: bool = True
) -> list[BoardFile]:
    """Build for `cfg` and copy to `port` (None: build only, into `build_dir`). Returns the built files."""
    with tempfile.TemporaryDirectory(prefix="magfuse-install-") as tmp:
        out = Path(build_dir) if build_dir else Path(tmp)
        files = build(firmware, out, cfg)
        if port is not None:
            from magfuse import redeploy

            redeploy.to_repl(port)  # a running node ignores Ctrl-C: it leaves for the REPL when asked
            copy_to_board(port, files, reset=reset)
        return files


# ---------------------------------------------------------------------------------------------- CLI


def _cmd_flash(args: argparse.Namespace) -> int:
    from magfuse import redeploy

    flash_args = dict(chip=args.chip, baud=args.baud, connect_attempts=args.connect_attempts)
    if args.erase or args.no_erase:  # the files go, or erase-flash is skipped and the filesystem stays
        flash(args.port, Path(args.image), erase=not args.no_erase, **flash_args)
    else:
        check_image(Path(args.image), args.chip)  # refuse a bad image before touching the board
        with redeploy.files_kept(args.port):
            flash(args.port, Path(args.image), **flash_args)
    print(f"magfuse: MicroPython written to the {args.chip} on {args.port}; next: magfuse board install")
    return 0


def _cmd_install(args: argparse.Namespace) -> int:
    if args.port is None and not args.build_only:
        raise UserError("give the board's serial port with --port (or --build-only to only compile)")
    if args.build_only and args.build is None:
        raise UserError("--build-only needs --build DIR to keep what it compiles")
    firmware = Path(args.firmware) if args.firmware else default_firmware_dir()
    cfg = board_config(args.role, args.id, Path(args.config) if args.config else None, args.hal)
    _, left = board_files(firmware)
    if left:
        print("magfuse: not for the board: " + ", ".join(str(p.relative_to(firmware)) for p in left))
    port = None if args.build_only else args.port
    files = install(port, cfg, firmware, Path(args.build) if args.build else None, reset=not args.no_reset)
    done = f"copied to {port}" if port else f"built in {args.build}"
    print(f"magfuse: {cfg['role']} {cfg['id']}: {len(files)} files {done}")
    print(f"magfuse: {site_key_line(cfg)}")
    return 0


def site_key_line(cfg: dict) -> str:
    """What the board does with its beacons: signs or checks them with the site key, or neither."""
    if cfg.get("site_key") is None:
        return beacon.UNSIGNED_SITE + " (docs/board-config.md, site_key)"
    what = "signed" if cfg["role"] == "anchor" else "checked"
    return f"beacons {what} with the site key (HMAC-SHA256, {len(cfg['site_key']) // 2} bytes)"


def register(subparsers) -> None:
    board = subparsers.add_parser(
        "board",
        help="flash MicroPython onto an ESP32 and install the firmware",
        description="Put MicroPython on an ESP32 (flash), then the magfuse firmware and board.json (install).",
        epilog="Example: magfuse board flash --port /dev/ttyUSB0 --image ESP32_GENERIC-20260101-v1.29.0.bin "
        "&& magfuse board install --port /dev/ttyUSB0 --role anchor --id 1",
    )
    actions = board.add_subparsers(dest="board_action", metavar="ACTION")
    actions.required = True

    p = actions.add_parser(
        "flash",
        help="erase the ESP32 and write a MicroPython firmware image",
        description="Check IMAGE with esptool image-info, then esptool erase-flash and write-flash at the "
        "chip's offset (0x1000 on the ESP32).",
        epilog="Example: magfuse board flash --port /dev/ttyUSB0 --image ESP32_GENERIC-20260101-v1.29.0.bin",
    )
    p.add_argument("--port", required=True, help="serial port of the board, e.g. /dev/ttyUSB0")
    p.add_argument("--image", required=True, help="MicroPython .bin for the chip (docs/flashing.md)")
    p.add_argument("--chip", default="esp32", choices=sorted(FLASH_OFFSETS), help="default: esp32")
    p.add_argument(
        "--baud",
        type=int,
        default=460800,
        help="baud rate for writing (default 460800; try 115200 if writing fails)",
    )
    p.add_argument(
        "--connect-attempts",
        type=int,
        default=None,
        metavar="N",
        help="esptool connection attempts (default esptool's 7; 0 = forever)",
    )
    p.add_argument("--no-erase", action="store_true", help="skip erase-flash (keeps the filesystem)")
    p.add_argument(
        "--erase",
        action="store_true",
        help="let the board's calib.json, model.mfq and settings go with the erase (by default they are "
        "copied off first and back after)",
    )
    p.set_defaults(func=_cmd_flash)

    p = actions.add_parser(
        "install",
        help="compile the firmware and copy it with board.json to a board",
        description="Compile firmware/lib, hal/esp32.py, anchor.py and mobile.py with mpy-cross for the "
        "ESP32, write board.json, copy everything with mpremote and reset the board.",
        epilog="Example: magfuse board install --port /dev/ttyUSB0 --role mobile --id 10 --config board.json",
    )
    p.add_argument("--port", help="serial port of the board, e.g. /dev/ttyUSB0, or a pyserial URL")
    p.add_argument("--role", required=True, choices=boardcfg.ROLES)
    p.add_argument(
        "--id", type=int, required=True, help="board id 1..254 (anchor ids as in --config anchors)"
    )
    p.add_argument(
        "--config",
        metavar="JSON",
        help="board.json keys to set (docs/board-config.md); --role, --id and --hal override it",
    )
    p.add_argument(
        "--hal",
        choices=boardcfg.HALS,
        default=None,
        help="hardware layer named in board.json (default: the --config file's, else esp32)",
    )
    p.add_argument("--firmware", metavar="DIR", help="firmware tree (default: this checkout's firmware/)")
    p.add_argument("--build", metavar="DIR", help="keep the compiled files here (default: a temporary dir)")
    p.add_argument("--build-only", action="store_true", help="compile into --build and copy nothing")
    p.add_argument(
        "--no-reset",
        action="store_true",
        help="simulated board: connect with mpremote resume and do not reset afterwards (the "
        "MicroPython unix port exits on a soft reset)",
    )
    p.set_defaults(func=_cmd_install)
