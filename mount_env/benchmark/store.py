"""The run store: one JSON line per finished run, appended, flushed and fsynced at once.

A killed process loses at most the line it was writing. On the next load such a torn last line,
a corrupt line, or a record that fails the store's schema is reported, moved to a side file
(``runs.rejected.jsonl`` beside ``runs.jsonl``) and cut off; the run it belonged to is simply run
again. One process at a time works on a store: :meth:`RunStore.locked` holds a lock file for the
whole run, and :meth:`RunStore.check_writable` finds a read-only store before anything runs.
"""

from __future__ import annotations

import json
import os
import stat
import tempfile
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

__all__ = [
    "RunStore",
    "StoreError",
    "atomic_output",
    "atomic_write_text",
    "current_umask",
]


class StoreError(ValueError):
    """A store (or an output folder) that cannot be used: locked, read-only or not a file.

    A ValueError, so that the experiment scripts exit with status 2 and the message.
    """


def current_umask() -> int:
    """The process's umask, read without changing it where Linux allows (no race with threads)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _mode_for(path: Path) -> int:
    """The mode a plain ``open(path, "w")`` would leave: the old file's, else 0o666 & ~umask."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        return 0o666 & ~current_umask()


@contextmanager
def atomic_output(path: str | os.PathLike[str]) -> Iterator[Path]:
    """A fresh, uniquely named temporary path beside ``path``; renamed over it on success.

    Readers see the old file or the new one, never a mixture; two writers never share a
    temporary file; on failure the temporary file is removed. The new file gets the mode a plain
    ``open`` would give it (mkstemp alone makes it 0o600).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(handle)
    tmp = Path(name)
    try:
        yield tmp
        os.chmod(tmp, _mode_for(path))
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write a whole text file atomically (see :func:`atomic_output`), flushed to disk."""
    with atomic_output(path) as tmp, open(tmp, "w", encoding="utf-8") as stream:
        stream.write(text)
        stream.flush()
        os.fsync(stream.fileno())


Validator = Callable[[Mapping[str, Any]], None]
"""Raises ValueError (the reason) for a record the store must not keep."""


class RunStore:
    """Finished runs in a JSONL file, keyed by each record's ``"key"`` (a string).

    ``validate`` is the schema every loaded record must pass (it raises ValueError with the
    reason); without it only the key is checked.
    """

    def __init__(self, path: str | os.PathLike[str], validate: Validator | None = None) -> None:
        self.path = Path(path)
        self.validate = validate
        self.dropped_lines: list[int] = []
        """1-based numbers of the lines the last :meth:`load` set aside."""
        self.rejected: list[tuple[int, str]] = []
        """(line number, reason) for every line the last :meth:`load` set aside."""

    @property
    def rejected_path(self) -> Path:
        """Where set-aside lines go: ``runs.jsonl`` → ``runs.rejected.jsonl``."""
        return self.path.with_name(f"{self.path.stem}.rejected{self.path.suffix}")

    @property
    def failures_path(self) -> Path:
        """Where failed jobs are recorded: ``runs.jsonl`` → ``runs.failures.jsonl``."""
        return self.path.with_name(f"{self.path.stem}.failures{self.path.suffix}")

    def record_failure(self, entry: Mapping[str, Any]) -> None:
        """Append one failed job (a JSON object) to :attr:`failures_path`, flushed to disk.

        Failures are not runs: a rerun tries the job again, and this file keeps the history.
        """
        try:
            with open(self.failures_path, "a", encoding="utf-8") as stream:
                stream.write(json.dumps(dict(entry)) + "\n")
                stream.flush()
                os.fsync(stream.fileno())
        except OSError as error:
            raise StoreError(
                f"run store {self.path}: cannot record a failed job in {self.failures_path} "
                f"({error.strerror or error})"
            ) from None

    @property
    def lock_path(self) -> Path:
        return self.path.with_name(f"{self.path.name}.lock")

    def _problem(self, line: bytes) -> tuple[dict[str, Any] | None, str]:
        try:
            record = json.loads(line)
        except ValueError as error:
            return None, f"not JSON ({error})"
        except RecursionError:
            return None, "not a record (JSON nested too deeply)"
        if not isinstance(record, dict):
            return None, f"not a JSON object but {type(record).__name__}"
        if not isinstance(record.get("key"), str):
            return None, f"'key' must be a string, got {record.get('key')!r}"
        if self.validate is not None:
            try:
                self.validate(record)
            except ValueError as error:
                return None, str(error)
            except (RecursionError, TypeError) as error:  # odd content: never wedge the store
                return None, f"not a valid record ({type(error).__name__}: {error})"
        return record, ""

    def _scan(
        self,
    ) -> tuple[dict[str, dict[str, Any]], list[bytes], list[tuple[int, str, bytes]]]:
        """The valid records by key (the first of any duplicates), the good lines, and the
        bad ones as (line number, reason, text); the file is only read."""
        records: dict[str, dict[str, Any]] = {}
        good: list[bytes] = []
        bad: list[tuple[int, str, bytes]] = []
        if not self.path.exists():
            return records, good, bad
        lines = self.path.read_bytes().split(b"\n")
        for number, line in enumerate(lines[:-1], start=1):
            if not line.strip():
                continue
            record, reason = self._problem(line)
            if record is None:
                bad.append((number, reason, line))
                continue
            good.append(line)
            records.setdefault(record["key"], record)
        if lines[-1].strip():  # the text after the last newline is a torn write
            reason = "torn last line (no newline: the writer was killed)"
            bad.append((len(lines), reason, lines[-1]))
        return records, good, bad

    def read(self) -> tuple[dict[str, dict[str, Any]], list[tuple[int, str]]]:
        """Every valid record by key, and (line number, reason) for each line :meth:`load`
        would set aside, without changing the file: for checking a store one must not alter,
        such as a committed result's."""
        records, _, bad = self._scan()
        return records, [(number, reason) for number, reason, _ in bad]

    def load(self) -> dict[str, dict[str, Any]]:
        """Every valid record by key (the first of any duplicates).

        Torn, corrupt and invalid lines are set aside (appended to :attr:`rejected_path` with
        their line number and reason, and removed from the store), and listed in
        :attr:`rejected`; the caller redoes their runs. Never raises on the file's content.
        """
        self.dropped_lines, self.rejected = [], []
        records, good, bad = self._scan()
        if bad:
            self.rejected = [(number, reason) for number, reason, _ in bad]
            self.dropped_lines = [number for number, _, _ in bad]
            try:
                self._set_aside(bad, good)
            except OSError as error:
                raise StoreError(
                    f"run store {self.path}: cannot set aside its {len(bad)} bad line(s) "
                    f"({error.strerror or error}); the store is unchanged"
                ) from None
        return records

    def _set_aside(self, bad: list[tuple[int, str, bytes]], good: list[bytes]) -> None:
        with open(self.rejected_path, "a", encoding="utf-8") as stream:
            for number, reason, line in bad:
                entry = {
                    "store": self.path.name,
                    "line": number,
                    "reason": reason,
                    "text": line.decode("utf-8", errors="replace"),
                }
                stream.write(json.dumps(entry) + "\n")
            stream.flush()
            os.fsync(stream.fileno())
        # The good lines as they were, byte for byte: a line json reads (it allows lone
        # surrogates) need not be strict UTF-8, and decoding it would wedge every rerun.
        with atomic_output(self.path) as tmp, open(tmp, "wb") as stream:
            stream.write(b"".join(line + b"\n" for line in good))
            stream.flush()
            os.fsync(stream.fileno())

    def append(self, record: dict[str, Any]) -> None:
        """Append one record durably: a single write of one line, then flush and fsync."""
        line = json.dumps(record, separators=(",", ":"), allow_nan=False) + "\n"
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            with open(self.path, "a", encoding="utf-8") as stream:
                stream.write(line)
                stream.flush()
                os.fsync(stream.fileno())
        except OSError as error:  # a full disk: say so; a torn line is set aside on the next load
            raise StoreError(
                f"run store {self.path}: cannot store a finished run ({error.strerror or error}); "
                "the runs stored before it are kept"
            ) from None

    def extend(self, records: Iterable[dict[str, Any]]) -> None:
        for record in records:
            self.append(record)

    def check_writable(self) -> None:
        """Raise :class:`StoreError` now if a finished run could not be stored later.

        Opens the store for appending (without writing) and creates and removes a file beside
        it, which is what appending and repairing need; called before any job runs.
        """
        try:
            if self.path.is_dir():
                raise StoreError(f"run store {self.path} is a folder, not a file")
            self.path.parent.mkdir(parents=True, exist_ok=True)
            if self.path.exists():
                with open(self.path, "a", encoding="utf-8"):
                    pass
            handle, probe = tempfile.mkstemp(dir=self.path.parent, prefix=f".{self.path.name}.")
            os.close(handle)
            os.unlink(probe)
        except OSError as error:
            raise StoreError(
                f"run store {self.path} is not writable ({error.strerror or error}); "
                "no run would be kept"
            ) from None

    @contextmanager
    def locked(self) -> Iterator[RunStore]:
        """Hold ``<store>.lock`` for the duration: a second process on the same store is refused
        at once with :class:`StoreError`, instead of running and storing every job again."""
        from filelock import FileLock, Timeout

        lock = FileLock(str(self.lock_path), timeout=0)
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            lock.acquire()
        except Timeout:
            raise StoreError(
                f"run store {self.path} is in use by another run (lock file {self.lock_path} is "
                "held); wait for that run to finish, or use another output folder"
            ) from None
        except OSError as error:
            raise StoreError(
                f"run store {self.path}: cannot create the lock file {self.lock_path} "
                f"({error.strerror or error}); the folder is not writable"
            ) from None
        try:
            yield self
        finally:
            lock.release()
