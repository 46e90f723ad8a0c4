"""No block of six or more lines repeated inside physics/ or commands/ (the same lines, beyond argument boilerplate).

Lines are compared stripped, without blank lines, comments, imports and lone brackets; windows made of argparse
options or of a function's parameter list are boilerplate.  A copy is a missing function: move it to one home.
"""

from __future__ import annotations

import re
from collections import defaultdict
from pathlib import Path

import tirl_phys

ROOT = Path(tirl_phys.__file__).parent
WINDOW = 6
UNITS = ("physics", "commands")
_TRIVIAL = {")", "],", "]", "}", "),", "(", "else:", "try:", "return out", "):"}
_ARGUMENT = re.compile(r"add_argument|help=|default=|metavar=|choices=|type=|action=|nargs=|required=|^f?\"|^\)")
_PARAMETER = re.compile(r"^\*?\w+(: [^=]+)?( = .+)?,$")  # one parameter of a signature (or a keyword argument)


def _lines(path: Path) -> list[tuple[int, str]]:
    out = []
    for number, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        s = raw.strip()
        if not s or s.startswith(("#", '"""', "import ", "from ")) or s in _TRIVIAL:
            continue
        out.append((number, s))
    return out


def _boilerplate(block: tuple[str, ...]) -> bool:
    return sum(bool(_ARGUMENT.search(s)) for s in block) >= 2 or all(_PARAMETER.match(s) for s in block)


def repeated_blocks() -> dict[tuple[str, ...], list[str]]:
    seen: dict[tuple[str, ...], list[str]] = defaultdict(list)
    for unit in UNITS:
        for path in sorted((ROOT / unit).rglob("*.py")):
            lines = _lines(path)
            for k in range(len(lines) - WINDOW + 1):
                block = tuple(s for _, s in lines[k : k + WINDOW])
                if not _boilerplate(block):
                    seen[block].append(f"{path.relative_to(ROOT.parent).as_posix()}:{lines[k][0]}")
    return {b: where for b, where in seen.items() if len(where) > 1}


def test_no_block_of_six_lines_is_repeated():
    dups = repeated_blocks()
    shown = [f"{' and '.join(where[:3])}: {' | '.join(block)[:160]}" for block, where in list(dups.items())[:10]]
    assert not dups, "repeated blocks:\n" + "\n".join(shown)
