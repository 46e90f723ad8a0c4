"""The run's journal: DIR/cases.jsonl, one JSON object per line, appended as results arrive.

Line kinds:
- ``{"kind": "run", "config": {...}}``: first line; what was asked (solver, suite, settings,
  seeds, limits).  ``--resume`` refuses a journal whose config differs from the new request.
- ``{"kind": "case", ...}``: one :class:`~.records.CaseRecord` per finished episode.
- ``{"kind": "timing", "run", "seed", "map_size", "agents", "cases", "wall_s", "cpu_s"}``:
  elapsed and CPU seconds of one finished task (a batch of a setting, or one planner case).

Every line is written whole and flushed at once, so an interrupted run loses at most the
episodes still running; a torn last line (the process killed mid-write) is dropped on resume.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from ..errors import InputError
from .records import CaseRecord

JOURNAL = "cases.jsonl"


class Journal:
    def __init__(self, directory: str | os.PathLike, config: dict, resume: bool = False) -> None:
        self.path = Path(directory) / JOURNAL
        self.config = config
        self.records: dict[tuple, CaseRecord] = {}
        self.timings: list[dict] = []
        if self.path.exists() and self.path.stat().st_size > 0:
            if not resume:
                raise InputError(
                    f"{self.path} holds results of an earlier run: pass --resume to continue it, or another --out"
                )
            self._read()
        else:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "w") as f:
                f.write(json.dumps({"kind": "run", "config": config}) + "\n")
                f.flush()
                os.fsync(f.fileno())
        self._file = open(self.path, "a")

    def _read(self) -> None:
        raw = self.path.read_bytes()
        good = raw[: raw.rfind(b"\n") + 1]  # a torn last line (no newline) is dropped
        lines = good.decode().splitlines()
        try:
            head = json.loads(lines[0])
        except (IndexError, json.JSONDecodeError):
            raise InputError(f"{self.path}: not a tirl-phys eval journal (bad first line)") from None
        if not isinstance(head, dict) or head.get("kind") != "run":
            raise InputError(f"{self.path}: not a tirl-phys eval journal (no run line)")
        if head.get("config") != json.loads(json.dumps(self.config)):
            diff = sorted(
                k
                for k in set(head.get("config", {})) | set(self.config)
                if head.get("config", {}).get(k) != json.loads(json.dumps(self.config)).get(k)
            )
            raise InputError(
                f"{self.path}: --resume with different settings than the interrupted run ({', '.join(diff)} differ)"
            )
        for lineno, line in enumerate(lines[1:], start=2):
            try:
                d = json.loads(line)
            except json.JSONDecodeError:
                raise InputError(f"{self.path}:{lineno}: corrupt line") from None
            if d.get("kind") == "case":
                rec = CaseRecord.from_json(d)
                self.records[rec.key] = rec
            elif d.get("kind") == "timing":
                self.timings.append(d)
        if len(good) != len(raw):
            with open(self.path, "r+b") as f:
                f.truncate(len(good))

    def add(self, rec: CaseRecord) -> None:
        if rec.key in self.records:  # a task redone after a crash: keep the first result
            return
        self.records[rec.key] = rec
        self._write(rec.to_json())

    def add_timing(self, run: str, seed, map_size, agents: int, cases: int, wall_s: float, cpu_s: float) -> None:
        t = {
            "kind": "timing",
            "run": run,
            "seed": seed,
            "map_size": map_size,
            "agents": agents,
            "cases": cases,
            "wall_s": round(float(wall_s), 4),
            "cpu_s": round(float(cpu_s), 4),
        }
        self.timings.append(t)
        self._write(t)

    def _write(self, obj: dict) -> None:
        self._file.write(json.dumps(obj) + "\n")
        self._file.flush()

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()

    def __enter__(self) -> Journal:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
