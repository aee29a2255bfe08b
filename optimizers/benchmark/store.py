"""The run store: one JSON line per finished run, appended, flushed and fsynced at once.

A killed process loses at most the line it was writing. On the next load such a torn last line is
detected, reported and cut off, and the run it belonged to is simply run again.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable
from pathlib import Path
from typing import Any

__all__ = ["RunStore", "atomic_write_text"]


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write a whole file so that readers see the old version or the new one, never a mixture."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as stream:
            stream.write(text)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


class RunStore:
    """Finished runs in a JSONL file, keyed by each record's ``"key"``."""

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.dropped_lines: list[int] = []
        """1-based numbers of the corrupt lines the last :meth:`load` removed."""

    def load(self) -> dict[str, dict[str, Any]]:
        """Every intact record by key (the first of any duplicates), repairing the file if torn."""
        self.dropped_lines = []
        if not self.path.exists():
            return {}
        raw = self.path.read_bytes()
        records: dict[str, dict[str, Any]] = {}
        good: list[bytes] = []
        lines = raw.split(b"\n")
        complete = lines[:-1]  # the text after the last newline is a torn write, if any
        for number, line in enumerate(complete, start=1):
            if not line.strip():
                continue
            try:
                record = json.loads(line)
                key = record["key"]
            except (ValueError, KeyError, TypeError):
                self.dropped_lines.append(number)
                continue
            good.append(line)
            records.setdefault(key, record)
        if lines[-1].strip():
            self.dropped_lines.append(len(lines))
        if self.dropped_lines:
            atomic_write_text(self.path, "".join(line.decode() + "\n" for line in good))
        return records

    def append(self, record: dict[str, Any]) -> None:
        """Append one record durably: a single write of one line, then flush and fsync."""
        line = json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n"
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(self.path, "a", encoding="utf-8") as stream:
            stream.write(line)
            stream.flush()
            os.fsync(stream.fileno())

    def extend(self, records: Iterable[dict[str, Any]]) -> None:
        for record in records:
            self.append(record)
