"""The README is short and true: every command and option it names exists, its cheap code blocks run.

Cheap blocks are the ones marked ``<!-- readme-test -->`` on the line above the fence: python blocks are
executed, bash blocks run each ``tirl-phys ...`` line through the CLI (exit status 0), from the repository root.
"""

from __future__ import annotations

import argparse
import json
import re
import shlex
from pathlib import Path

import pytest

from tirl_phys.cli import build_parser, main

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
USER_DOCS = [README, *sorted((ROOT / "docs").glob("*.md")), ROOT / "policies" / "README.md", ROOT / "CHANGELOG.md"]
MARK = "<!-- readme-test -->"
#: the command table's marked spot for commands whose rows are still to come
PENDING = re.compile(r"<!-- new commands: ([a-z0-9, -]+) \(")


def _text() -> str:
    return README.read_text(encoding="utf-8")


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(sub.choices)


def _invocations(text: str) -> list[str]:
    """Every ``tirl-phys ...`` the README shows: in code spans (table cells too) and on code-block lines."""
    found = [m.group(1).replace("\\|", "|") for m in re.finditer(r"`(tirl-phys [^`]+)`", text)]
    in_block = False
    for line in text.splitlines():
        if line.startswith("```"):
            in_block = not in_block
        elif in_block:
            found += re.findall(r"(?:^|\.venv/bin/)(tirl-phys [^#]+)", line.strip())
    return found


def _blocks(text: str) -> list[tuple[str, str]]:
    """(language, body) of the code blocks marked cheap."""
    return [(m.group(1), m.group(2)) for m in re.finditer(MARK + r"\n```(\w+)\n(.*?)\n```", text, re.S)]


def test_readme_is_at_most_300_lines():
    assert len(_text().splitlines()) <= 300


#: the result pages whose commands must run as written too (the README's are checked above)
RESULT_PAGES = [
    "docs/baselines.md",
    "docs/evaluation.md",
    "docs/physics.md",
    "docs/performance.md",
    "policies/README.md",
]


@pytest.mark.parametrize("page", ["README.md", *RESULT_PAGES])
def test_every_documented_command_and_option_exists(page):
    parsers = _subparsers()
    seen = set()
    for inv in _invocations((ROOT / page).read_text(encoding="utf-8")):
        words = inv.split()
        name = words[1]
        if name.startswith("-") or name.isupper():  # tirl-phys --help, tirl-phys COMMAND --help
            continue
        assert name in parsers, f"{page} names a command that does not exist: {inv!r}"
        seen.add(name)
        known = {s for a in parsers[name]._actions for s in a.option_strings}
        for opt in re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", inv):
            assert opt in known, f"{page}: tirl-phys {name} has no option {opt} ({inv!r})"
    assert seen or page != "README.md", "no tirl-phys command found in the README"


def test_every_command_has_a_row_in_the_command_table():
    text = _text()
    rows = set(re.findall(r"^\| `tirl-phys ([a-z0-9-]+)", text, re.M))
    pending = {w.strip() for m in PENDING.finditer(text) for w in m.group(1).split(",")}
    missing = set(_subparsers()) - rows - pending
    assert not missing, f"commands without a row in the README's command table: {sorted(missing)}"


@pytest.mark.parametrize("index", range(len(_blocks(README.read_text(encoding="utf-8")))))
def test_cheap_code_blocks_run(index, monkeypatch, capsys):
    lang, body = _blocks(_text())[index]
    monkeypatch.chdir(ROOT)
    if lang == "python":
        exec(compile(body, f"README block {index}", "exec"), {"__name__": "readme"})
        return
    assert lang == "bash", lang
    lines = [ln.strip() for ln in body.splitlines() if ln.strip() and not ln.strip().startswith("#")]
    assert lines
    for line in lines:
        argv = shlex.split(line)
        assert argv[0] == "tirl-phys", line
        code = main(argv[1:])
        err = capsys.readouterr().err
        assert code == 0, f"{line}: exit {code}: {err}"


def test_user_docs_name_no_issue_numbers():
    for path in USER_DOCS:
        text = path.read_text(encoding="utf-8")
        hits = re.findall(r".{0,30}\b[Ii]ssues? #?\d+.{0,20}", text)
        assert not hits, f"{path.relative_to(ROOT)}: {hits}"


def test_policies_readme_figures_are_the_model_cards():
    """policies/README.md's sampled / argmax table is exactly what the model cards hold."""
    text = (ROOT / "policies" / "README.md").read_text(encoding="utf-8")
    for name in ("tirl", "tirl_lowalpha", "tirl_alpha02", "tirl_imitation", "res2", "tirl_pe"):
        card = json.loads((ROOT / "policies" / f"{name}.json").read_text())
        row = next(ln for ln in text.splitlines() if ln.startswith(f"| `{name}.pt` | `"))
        greedy = {(r["map_size"], r["agents"]): r["success_rate"] for r in card["dhc_eval"]["greedy"]}
        cells = [f"{r['success_rate']:.3f} / {greedy[(r['map_size'], r['agents'])]:.3f}"
                 for r in card["dhc_eval"]["sampled"]]  # fmt: skip
        for cell in cells:
            assert f"| {cell} |" in row, (name, cell, row)
