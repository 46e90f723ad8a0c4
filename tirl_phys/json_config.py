"""The one JSON-file reader of every configuration and input file (scenario, plan, fleet, thresholds, report).

    d = read_json(path, "fleet file")                       # InputError: "PATH: fleet file not found", ...
    check_keys(d, {"name", "latency"}, path, "fleet field")  # InputError naming an unknown key and the file

Every problem is one :class:`~tirl_phys.errors.InputError` that names the file: a missing file, a
directory, an unreadable or binary file, invalid JSON (with line and column), a top-level value that is
not an object, or a key the reader does not know (a misspelt optional key is refused, never ignored;
the message suggests the closest known key).
"""

from __future__ import annotations

import difflib
import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from .errors import InputError


def read_json(
    path: str | os.PathLike,
    what: str = "file",
    *,
    missing: str | None = None,
    obj: bool = False,
    error: type[InputError] = InputError,
) -> Any:
    """The JSON value in ``path``.

    ``what`` names the file in messages ("fleet file": "PATH: fleet file not found"); ``missing``
    replaces that message's tail (e.g. "no such file (run tirl-phys eval first)"); ``obj``: the value
    must be a JSON object; ``error``: the InputError subclass raised (ScenarioError for scenarios).
    """
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error(f"{p}: {missing or f'{what} not found'}") from None
    except IsADirectoryError:
        raise error(f"{p}: is a folder, not a {what}") from None
    except UnicodeDecodeError:
        raise error(f"{p}: not a text file") from None
    except OSError as exc:
        raise error(f"{p}: cannot be read ({exc.strerror or exc})") from None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise error(f"{p}: invalid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})") from None
    if obj and not isinstance(value, dict):
        raise error(f"{p}: expected a JSON object, got {type(value).__name__}")
    return value


def where(source: str | os.PathLike | None) -> str:
    """The ``"PATH: "`` prefix of a message about ``source`` (empty when the data came from no file)."""
    return f"{source}: " if source else ""


def check_keys(
    data: Mapping,
    known: Iterable[str],
    source: str | os.PathLike | None,
    what: str = "key",
    error: type[InputError] = InputError,
) -> None:
    """InputError naming the first key of ``data`` that is not in ``known`` (and the file it came from)."""
    names = sorted(known)
    for key in data:
        if key not in names:
            close = difflib.get_close_matches(str(key), names, n=1)
            hint = f"; did you mean {close[0]}?" if close else ""
            raise error(f"{where(source)}{what} {key} is unknown (known: {', '.join(names)}){hint}")
