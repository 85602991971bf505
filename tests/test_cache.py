"""The one disk cache (torchsgfp.cache): keys, atomic writes, the size limit and its LRU eviction,
and which modules may be cached from."""
import copy
import os
from pathlib import Path

import pytest
import torch

from torchsgfp import cache
from torchsgfp.errors import InvalidInputError


@pytest.fixture(autouse=True)
def folder(tmp_path, monkeypatch):
    monkeypatch.setenv("TORCHSGFP_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv(cache.LIMIT_VARIABLE, raising=False)
    return tmp_path / "cache"


def put(name: str, size: int) -> Path | None:
    return cache.write("test", cache.key(name), ".bin", lambda path: path.write_bytes(b"x" * size))


def name(entry: str) -> str:
    return f"test-{cache.key(entry)}.bin"


def entries(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir()) if folder.is_dir() else []


def test_the_limit_defaults_to_at_most_a_gigabyte_and_reads_sizes(monkeypatch):
    assert cache.size_limit() == 10**9
    for text, expected in (("500M", 5 * 10**8), ("2g", 2 * 10**9), ("123456", 123456), ("1.5K", 1500), ("0", 0)):
        monkeypatch.setenv(cache.LIMIT_VARIABLE, text)
        assert cache.size_limit() == expected
    monkeypatch.setenv(cache.LIMIT_VARIABLE, "lots")
    with pytest.raises(InvalidInputError, match="TORCHSGFP_CACHE_LIMIT"):
        cache.size_limit()


def test_least_recently_used_entries_go_first(folder, monkeypatch):
    monkeypatch.setenv(cache.LIMIT_VARIABLE, "250")
    put("a", 100)
    put("b", 100)
    os.utime(folder / name("a"), ns=(1, 1))  # a is older than b ...
    os.utime(folder / name("b"), ns=(2, 2))
    assert cache.read("test", cache.key("a"), ".bin", Path.read_bytes) == b"x" * 100  # ... until it is read
    assert put("c", 100) is not None
    assert entries(folder) == sorted([name("a"), name("c")])  # b, the least recently used, went
    assert put("huge", 300) is None and entries(folder) == sorted([name("a"), name("c")])  # over the limit alone
    assert cache.read("test", cache.key("b"), ".bin", Path.read_bytes) is None


def test_files_the_cache_did_not_write_are_left_alone(folder, monkeypatch):
    folder.mkdir()
    (folder / "notes.txt").write_bytes(b"y" * 500)
    monkeypatch.setenv(cache.LIMIT_VARIABLE, "150")
    put("a", 100)
    put("b", 100)
    assert entries(folder) == sorted(["notes.txt", name("b")])


def test_a_limit_of_zero_writes_nothing(folder, monkeypatch):
    monkeypatch.setenv(cache.LIMIT_VARIABLE, "0")
    assert put("a", 10) is None and entries(folder) == []


def test_a_failed_write_leaves_no_entry_and_a_bad_entry_is_removed(folder):
    def broken(path: Path) -> None:
        path.write_bytes(b"half")
        raise OSError("disk full")

    assert cache.write("test", cache.key("a"), ".bin", broken) is None
    assert entries(folder) == []  # neither the entry nor its temporary file
    put("b", 10)

    def refuse(path: Path) -> bytes:
        raise ValueError("not this format")

    assert cache.read("test", cache.key("b"), ".bin", refuse) is None
    assert entries(folder) == []


def test_keys_tell_their_parts_apart(tmp_path):
    assert cache.key("ab", "c") != cache.key("a", "bc")
    assert cache.key(torch.zeros(2)) != cache.key(torch.zeros(2, dtype=torch.float64))
    assert cache.key(torch.zeros(2)) != cache.key(torch.zeros(1, 2))
    assert cache.key(0.2) != cache.key(0.20000000000000018)
    assert cache.key({"a": 1, "b": [2, {"c": 3, "d": 4}]}) == cache.key({"b": [2, {"d": 4, "c": 3}], "a": 1})
    assert cache.key({"a": 1}) != cache.key({"a": 2})
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("same")
    b.write_text("same")
    assert cache.key(a) == cache.key(b)  # a file by its bytes
    b.write_text("other")
    assert cache.key(a) != cache.key(b)


def test_only_a_module_as_saved_has_a_fingerprint():
    m = torch.nn.Linear(3, 2)
    assert cache.saved_fingerprint(m) is None  # never saved
    cache.mark_saved(m)
    saved = cache.saved_fingerprint(m)
    assert saved == cache.fingerprint(copy.deepcopy(m))
    with torch.no_grad():
        m.weight.data = m.weight.data.clone()  # the same contents in new tensors
    assert cache.saved_fingerprint(m) == saved
    with torch.no_grad():
        m.weight.add_(1e-6)  # a training step, a finite difference
    assert cache.saved_fingerprint(m) is None
