"""The run store's record schema (bad records are set aside and redone, never ranked), the file
modes of atomic writes, and unique temporary files."""

from __future__ import annotations

import json
import math
import os
import stat
from pathlib import Path

import pytest

from mount_env.benchmark import RunStore, atomic_write_text, check_record
from mount_env.benchmark.comparison import ComparisonSettings, run
from mount_env.benchmark.report import _figure, _save
from mount_env.benchmark.stats import summarize
from mount_env.benchmark.store import atomic_output

OPTIMIZERS = ("random", "cmaes")


def small_settings(out: Path, **overrides) -> ComparisonSettings:
    values = {
        "optimizers": OPTIMIZERS,
        "budget": 80,
        "seeds": 2,
        "env_id": "mount_env/EngineMount-v0",
        "out": out,
        "workers": 1,
        "progress": False,
    }
    values.update(overrides)
    return ComparisonSettings(**values)


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict]:
    """A small finished comparison: its folder and its result."""
    out = tmp_path_factory.mktemp("finished")
    return out, run(small_settings(out))


def _lines(out: Path) -> list[str]:
    return (out / "runs.jsonl").read_text().splitlines()


def _copy_store(finished_out: Path, out: Path) -> list[dict]:
    out.mkdir()
    (out / "runs.jsonl").write_text((finished_out / "runs.jsonl").read_text())
    return [json.loads(line) for line in _lines(out)]


def test_every_stored_record_passes_the_schema(finished):
    out, _ = finished
    for line in _lines(out):
        check_record(json.loads(line))


def _nan(record):
    record["best_value"] = math.nan  # json.dumps writes NaN, which json.loads accepts


def _drop_trace(record):
    del record["trace"]


def _string_budget(record):
    record["budget"] = "80"


def _list_key(record):
    record["key"] = [record["key"]]


def _bool_seed(record):
    record["seed"] = True


def _foreign_key(record):
    record["key"] = "0" * 24


def _trace_disagrees(record):
    record["trace"][-1][1] = record["best_value"] * 0.5


def _not_an_object(record):
    return [record]


@pytest.mark.parametrize(
    ("corrupt", "reason"),
    [
        (_nan, "'best_value' must be null (no feasible design) or a finite number"),
        (_drop_trace, "missing field 'trace'"),
        (_string_budget, "'budget' must be an integer >= 1"),
        (_list_key, "'key' must be a string"),
        (_bool_seed, "'seed' must be an integer >= 0"),
        (_foreign_key, "is not the hash of the record's job"),
        (_trace_disagrees, "'trace' ends at"),
        (_not_an_object, "not a JSON object"),
    ],
)
def test_a_bad_record_is_set_aside_reported_and_redone_never_ranked(
    finished, tmp_path, capsys, corrupt, reason
):
    finished_out, first = finished
    out = tmp_path / "cmp"
    records = _copy_store(finished_out, out)
    victim = records[1]
    replaced = corrupt(victim)
    records[1] = victim if replaced is None else replaced
    (out / "runs.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))

    again = run(small_settings(out))  # no crash

    assert again["ran"] == 1 and again["skipped"] == 3
    stderr = capsys.readouterr().err
    assert "removed 1 torn, corrupt or invalid line(s)" in stderr
    assert "line 2: " in stderr and reason in stderr
    rejected = [json.loads(line) for line in (out / "runs.rejected.jsonl").read_text().splitlines()]
    assert [(r["line"], reason in r["reason"]) for r in rejected] == [(2, True)]
    # The run was redone: same result as the intact comparison, every stored record valid.
    assert again["table"] == first["table"]
    for line in _lines(out):
        check_record(json.loads(line))
    assert len(_lines(out)) == 4


def test_a_nan_is_never_ranked():
    good = {"optimizer": "a", "seed": 0, "best_value": 100.0, "trace": [[1, 100.0]]}
    nan = {"optimizer": "b", "seed": 0, "best_value": math.nan, "trace": [[1, 50.0]]}
    good["wall_time_s"] = nan["wall_time_s"] = 0.0
    with pytest.raises(ValueError, match="non-finite best value"):
        summarize([good, nan], 90.0)


def test_a_store_without_a_schema_checks_the_key_only(tmp_path):
    path = tmp_path / "runs.jsonl"
    path.write_text('{"key": ["a"]}\n{"key": "b", "v": 1}\n[1, 2]\n')
    store = RunStore(path)
    assert store.load() == {"b": {"key": "b", "v": 1}}
    assert store.dropped_lines == [1, 3]
    assert path.read_text() == '{"key": "b", "v": 1}\n'


def test_read_finds_what_load_would_keep_and_set_aside_without_changing_the_file(tmp_path):
    path = tmp_path / "runs.jsonl"
    text = '{"key": ["a"]}\n{"key": "b", "v": 1}\n[1, 2]\n{"key": "c"'  # the last line torn
    path.write_text(text)
    store = RunStore(path)
    records, bad = store.read()
    assert records == {"b": {"key": "b", "v": 1}}
    assert [number for number, _ in bad] == [1, 3, 4] and "torn" in bad[-1][1]
    assert path.read_text() == text and not store.rejected_path.exists()
    assert store.load() == records and store.dropped_lines == [1, 3, 4]  # load agrees, then repairs
    assert RunStore(tmp_path / "none.jsonl").read() == ({}, [])


def test_a_deeply_nested_line_is_set_aside_not_a_crash(finished, tmp_path):
    finished_out, _ = finished
    out = tmp_path / "cmp"
    records = _copy_store(finished_out, out)
    deep = b"[" * 200_000 + b"]" * 200_000
    with open(out / "runs.jsonl", "ab") as stream:
        stream.write(deep + b"\n")
    store = RunStore(out / "runs.jsonl", validate=check_record)
    for _ in range(2):  # the second load finds the store repaired
        assert set(store.load()) == {r["key"] for r in records}
    [rejected] = [json.loads(line) for line in store.rejected_path.read_text().splitlines()]
    assert rejected["line"] == len(records) + 1 and "nested too deeply" in rejected["reason"]


def test_a_record_with_a_lone_surrogate_survives_the_repair_of_another_line(finished, tmp_path):
    finished_out, _ = finished
    out = tmp_path / "cmp"
    records = _copy_store(finished_out, out)
    # json reads a lone surrogate written raw (0xed 0xa0 0x80) or escaped; neither is UTF-8 text.
    raw = json.dumps({**records[0], "note": "@"}).encode().replace(b"@", b"\xed\xa0\x80")
    escaped = json.dumps({**records[1], "note": "\ud800"}).encode()
    lines = [raw, escaped, *(json.dumps(r).encode() for r in records[2:]), b"garbage"]
    (out / "runs.jsonl").write_bytes(b"\n".join(lines) + b"\n")
    store = RunStore(out / "runs.jsonl", validate=check_record)
    for _ in range(2):
        loaded = store.load()
        assert set(loaded) == {r["key"] for r in records}
    assert loaded[records[0]["key"]]["note"] == loaded[records[1]["key"]]["note"] == "\ud800"
    assert (out / "runs.jsonl").read_bytes() == b"\n".join(lines[:-1]) + b"\n"


def test_a_full_disk_while_storing_a_run_is_a_store_error(tmp_path, monkeypatch):
    import builtins
    import errno

    from mount_env.benchmark.store import StoreError

    store = RunStore(tmp_path / "runs.jsonl")
    real_open = builtins.open

    def full(path, mode="r", *args, **kwargs):
        if Path(path) == store.path and "a" in mode:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return real_open(path, mode, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", full)
    with pytest.raises(StoreError, match=r"cannot store a finished run \(No space left on device"):
        store.append({"key": "a"})


# --- file modes ------------------------------------------------------------------------------


@pytest.fixture
def umask():
    """Set the umask for one test, then restore it."""
    previous = os.umask(0o022)
    os.umask(previous)

    def set_mask(mask: int) -> None:
        os.umask(mask)

    yield set_mask
    os.umask(previous)


@pytest.mark.parametrize(("mask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_atomic_writes_honour_the_umask_like_a_plain_open(tmp_path, umask, mask, mode):
    umask(mask)
    atomic_write_text(tmp_path / "new.md", "x")
    with open(tmp_path / "plain.md", "w") as stream:
        stream.write("x")
    assert stat.S_IMODE((tmp_path / "new.md").stat().st_mode) == mode
    assert stat.S_IMODE((tmp_path / "plain.md").stat().st_mode) == mode


def test_an_atomic_rewrite_keeps_the_files_mode(tmp_path, umask):
    umask(0o022)
    path = tmp_path / "results.md"
    path.write_text("old")
    path.chmod(0o640)
    atomic_write_text(path, "new")
    assert path.read_text() == "new" and stat.S_IMODE(path.stat().st_mode) == 0o640


def test_outputs_and_a_repaired_store_are_readable_by_others(tmp_path, umask):
    umask(0o022)
    out = tmp_path / "cmp"
    run(small_settings(out, optimizers=("random",), seeds=1))
    with open(out / "runs.jsonl", "a") as stream:
        stream.write('{"torn"')
    (out / "runs.jsonl").chmod(0o644)
    run(small_settings(out, optimizers=("random",), seeds=1))  # repairs the store
    for name in ("results.md", "results.csv", "timings.md", "runs.jsonl", "convergence.png"):
        assert stat.S_IMODE((out / name).stat().st_mode) == 0o644, name


# --- unique temporary files ------------------------------------------------------------------


def test_two_writers_of_one_plot_never_share_a_temporary_file(tmp_path):
    """A second writer saving the same plot while the first is mid-save (two compare.py runs on
    one folder) used to rename the shared temporary file away under the first."""
    path = tmp_path / "convergence.png"
    figure, axes = _figure()
    axes.plot([1, 2], [3, 4])
    inner, _ = _figure()
    original = type(figure).savefig

    def savefig_with_a_rival(self, target, **kwargs):
        original(self, target, **kwargs)
        if self is figure:
            _save(inner, path)  # the rival finishes first

    type(figure).savefig = savefig_with_a_rival
    try:
        _save(figure, path)
    finally:
        type(figure).savefig = original
    assert path.stat().st_size > 0
    assert not [p for p in tmp_path.iterdir() if p.name != path.name], "no temporary file left"


def test_atomic_output_paths_are_unique_and_removed_on_failure(tmp_path):
    target = tmp_path / "results.md"
    with atomic_output(target) as first, atomic_output(target) as second:
        assert first != second
        first.write_text("1")
        second.write_text("2")
    assert target.read_text() == "1"  # the outer one is renamed last
    with pytest.raises(RuntimeError), atomic_output(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError
    assert target.read_text() == "1" and sorted(tmp_path.iterdir()) == [target]
