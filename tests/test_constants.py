"""The HMC5883L's units have one home, firmware/lib/hmc5883l.py (issue #13, "constants once").

The gain table (datasheet Table 9) and the overflow code -4096 may appear as code only there; everywhere else
in host/, firmware/ and tools/ imports them (magfuse.fw.hmc5883l on the host, hmc5883l on the board).
Comments and strings that mention the datasheet's value are not code: the check reads Python tokens.
"""

from __future__ import annotations

import io
import tokenize
from pathlib import Path

from conftest import ROOT

HOME = ROOT / "firmware" / "lib" / "hmc5883l.py"
GAIN_TABLE = ("1370", "1090", "820", "660", "440", "390", "330", "230")


def _sources() -> list[Path]:
    found = []
    for top in ("host", "firmware", "tools"):
        found += [p for p in sorted((ROOT / top).rglob("*.py")) if "__pycache__" not in p.parts]
    return [p for p in found if p.resolve() != HOME.resolve()]


def _code_tokens(path: Path) -> list[tokenize.TokenInfo]:
    """The file's tokens, less comments, strings (docstrings included) and layout."""
    skip = {
        tokenize.COMMENT,
        tokenize.STRING,
        tokenize.NL,
        tokenize.NEWLINE,
        tokenize.INDENT,
        tokenize.DEDENT,
    }
    skip |= {
        getattr(tokenize, n)
        for n in ("FSTRING_START", "FSTRING_MIDDLE", "FSTRING_END")
        if hasattr(tokenize, n)
    }
    text = path.read_text(encoding="utf-8")
    return [t for t in tokenize.generate_tokens(io.StringIO(text).readline) if t.type not in skip]


def _literals(path: Path) -> list[str]:
    """Where the file writes -4096 or the gain table as code: 'line N: what'."""
    toks = _code_tokens(path)
    hits = []
    for i, t in enumerate(toks):
        if t.type == tokenize.NUMBER and t.string == "4096" and i and toks[i - 1].string == "-":
            hits.append(f"line {t.start[0]}: -4096")
        if t.type == tokenize.NUMBER and t.string == GAIN_TABLE[0]:
            numbers = [u.string for u in toks[i : i + 2 * len(GAIN_TABLE)] if u.string != ","]
            if tuple(numbers[: len(GAIN_TABLE)]) == GAIN_TABLE:
                hits.append(f"line {t.start[0]}: the gain table")
    return hits


def test_the_units_live_in_the_driver():
    text = HOME.read_text(encoding="utf-8")
    assert "GAIN_LSB_PER_GAUSS = (1370, 1090, 820, 660, 440, 390, 330, 230)" in text
    assert "OVERFLOW = const(-4096)" in text


def test_the_check_tells_code_from_text(tmp_path):
    probe = tmp_path / "probe.py"
    probe.write_text(
        '"""Reads -4096 on overflow; (1370, 1090, 820, 660, 440, 390, 330, 230)."""\n'
        "x = 2 - 4096  # -4096\n"
        "T = (1370, 1090, 820,\n     660, 440, 390, 330, 230)\n"
        "z = -4096\n"
    )
    assert _literals(probe) == ["line 2: -4096", "line 3: the gain table", "line 5: -4096"]


def test_no_copies_of_the_units():
    copies = [f"{p.relative_to(ROOT)} {hit}" for p in _sources() for hit in _literals(p)]
    assert not copies, "import GAIN_LSB_PER_GAUSS / OVERFLOW from hmc5883l instead: " + "; ".join(copies)
