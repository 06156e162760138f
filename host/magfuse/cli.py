"""The `magfuse` command: one verb per step of the user's workflow.

Each verb lives in the module that does the work and registers itself here through `register(subparsers)`,
so this file stays a table of contents.
"""

from __future__ import annotations

import argparse
import sys

from magfuse import __version__, checks
from magfuse.errors import UserError

# Modules that contribute verbs, in the order `magfuse --help` lists them.
_VERB_MODULES = (
    "magfuse.plan",
    "magfuse.collect",
    "magfuse.calibrate",
    "magfuse.datasets",
    "magfuse.train",
    "magfuse.scantrain",  # train --scans: adds its options to the train verb
    "magfuse.evaluate",
    "magfuse.mapping.cli",
    "magfuse.export",
    "magfuse.positioning",
    "magfuse.board",
    "magfuse.sim.cli",
    "magfuse.sim.trackscsv",  # sim-tracks
    "magfuse.demo",
    "magfuse.serve.cli",
)


class _Parser(argparse.ArgumentParser):
    """argparse, with a usage error as one line (the verb's --help has the usage) and exit status 2."""

    def error(self, message: str):
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="magfuse",
        description="Indoor positioning from ESP32 RSSI and HMC5883L magnetometer fingerprints.",
        epilog="Example: magfuse sim render --scenario lab --out out/lab",
    )
    parser.add_argument("--version", action="version", version=f"magfuse {__version__}")
    sub = parser.add_subparsers(dest="verb", metavar="VERB")
    sub.required = True
    import importlib

    for name in _VERB_MODULES:
        importlib.import_module(name).register(sub)
    return parser


def _check_common(args: argparse.Namespace) -> None:
    """What an option means in every verb that has it, checked once here before the verb runs: a --seed
    is a whole number 0..2^32-1 (numpy's and the simulator's seeds), a board's --id (board install, sim
    board) 1..254 (docs/board-config.md)."""
    if getattr(args, "seed", None) is not None:
        checks.seed(args.seed)
    if getattr(args, "id", None) is not None:
        checks.whole("--id", args.id, 1, 254)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        _check_common(args)
        return int(args.func(args) or 0)
    except UserError as exc:
        print(f"magfuse: error: {exc}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print("magfuse: interrupted", file=sys.stderr)
        return 130
