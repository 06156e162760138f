"""Running the board tools (esptool, mpremote, mpy-cross) and their failures as one sentence naming the port.

    rc, out = boardtools.run([sys.executable, "-m", "esptool", "image-info", str(image)], echo=False)
    if rc != 0:
        raise UserError(boardtools.esptool_failure(port, out, "image-info"))

magfuse.board (flash, install) and magfuse.redeploy (the REPL command, keeping the board's files) share it.
"""

from __future__ import annotations

import importlib.util
import io
import re
import subprocess
import sys

from magfuse.errors import UserError


def run(argv: list[str], echo: bool = True) -> tuple[int, str]:
    """Run a tool, echoing its output as it comes (esptool's progress), and return (rc, all output)."""
    try:
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
    except OSError as exc:
        raise UserError(f"cannot run {argv[0]}: {exc}") from exc
    stdout = proc.stdout
    assert isinstance(stdout, io.BufferedIOBase)  # stdout=PIPE in binary mode
    chunks = []
    for chunk in iter(lambda: stdout.read1(4096), b""):
        chunks.append(chunk)
        if echo:
            sys.stdout.write(chunk.decode(errors="replace"))
            sys.stdout.flush()
    return proc.wait(), b"".join(chunks).decode(errors="replace")


def require(module: str, package: str) -> None:
    if importlib.util.find_spec(module) is None:
        raise UserError(f"{package} is not installed in this Python: pip install {package}")


def fatal_line(output: str) -> str:
    """esptool's own one-line reason ("A fatal error occurred: ..."), else its last non-empty line."""
    m = re.search(r"A fatal error occurred: (.+)", output)
    if m:
        return m.group(1).strip().rstrip(".")
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    return lines[-1] if lines else "no output"


def esptool_failure(port: str, output: str, step: str) -> str:
    """The sentence for a failed esptool run on `port`."""
    if "Could not open" in output:
        return (
            f"no board answers on {port}: the port does not exist or is busy (esptool could not open it; "
            "check the cable, `ls /dev/ttyUSB* /dev/ttyACM*`, and that no serial monitor holds it)"
        )
    if "No serial data received" in output:
        return (
            f"no board answers on {port}: the ESP32 bootloader sent nothing back (esptool: No serial data "
            "received); check that the board is powered and hold BOOT while esptool connects"
        )
    if "Wrong boot mode" in output:
        return (
            f"the ESP32 on {port} is not in download mode (esptool: {fatal_line(output)}); hold BOOT "
            "and tap EN while esptool connects"
        )
    if "Invalid head of packet" in output or "Timed out waiting for packet" in output:
        return (
            f"the link to the ESP32 on {port} failed during {step} (esptool: {fatal_line(output)}); "
            "retry with --baud 115200"
        )
    return f"esptool {step} failed on {port}: {fatal_line(output)}"


def mpremote_failure(port: str, output: str) -> str:
    """The sentence for a failed mpremote run on `port`."""
    if "failed to access" in output or "no device found" in output:
        return (
            f"no board answers on {port}: mpremote could not open it (no such port, or another program "
            "such as a serial monitor holds it)"
        )
    if "could not enter raw repl" in output:
        return (
            f"no board answers on {port}: mpremote could not reach MicroPython's raw REPL (no MicroPython on "
            "it yet, or our firmware running, which turns Ctrl-C off; `make flash` erases and starts over, "
            "see docs/flashing.md)"
        )
    if "disconnected" in output or "Input/output error" in output:
        return (
            f"the board on {port} went away during install ({last_line(output)}); for a simulated board "
            "use --no-reset"
        )
    return f"mpremote failed on {port}: {last_line(output)}"


def last_line(output: str) -> str:
    lines = [ln.strip() for ln in output.splitlines() if ln.strip()]
    return lines[-1].removeprefix("mpremote: ") if lines else "no output"
