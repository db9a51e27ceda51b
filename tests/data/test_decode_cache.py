"""io.decode_cache: one decode per unchanged panorama file, a copy per read, bounded memory."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from layoutmvs.io import images
from layoutmvs.io.decode_cache import DecodeCache, file_identity


def _png(path: Path, value: int, w: int = 128) -> Path:
    arr = np.full((w // 2, w, 3), value, np.uint8)
    arr[0, 0] = (value + 1) % 256
    Image.fromarray(arr).save(path)
    return path


@pytest.fixture()
def counted(monkeypatch: pytest.MonkeyPatch) -> list[Path]:
    """read_rgb_panorama with a fresh cache; the list of paths _decode decoded."""
    monkeypatch.setattr(images, "DECODED", DecodeCache())
    seen: list[Path] = []
    decode = images._decode

    def counting(path, *args, **kwargs):  # type: ignore[no-untyped-def]
        seen.append(Path(path))
        return decode(path, *args, **kwargs)

    monkeypatch.setattr(images, "_decode", counting)
    return seen


def test_an_unchanged_file_is_decoded_once_and_each_read_is_its_own_copy(tmp_path: Path, counted: list[Path]) -> None:
    p = _png(tmp_path / "a.png", 40)
    first = images.read_rgb_panorama(p)
    second = images.read_rgb_panorama(p)
    second[:] = 0  # the caller's own array
    third = images.read_rgb_panorama(p)
    assert counted == [p]
    assert third[1, 1, 0] == 40 and third[0, 0, 0] == 41
    np.testing.assert_array_equal(first, third)
    assert not np.shares_memory(first, third) and not np.shares_memory(second, third)
    assert images.DECODED.hits == 2 and images.DECODED.misses == 1


def test_a_rewritten_file_is_decoded_again(tmp_path: Path, counted: list[Path]) -> None:
    p = _png(tmp_path / "a.png", 40)
    assert images.read_rgb_panorama(p)[1, 1, 0] == 40
    _png(p, 90)
    st = p.stat()
    os.utime(p, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))  # a new mtime even on a coarse clock
    assert images.read_rgb_panorama(p)[1, 1, 0] == 90
    assert len(counted) == 2


def test_other_arguments_are_other_entries_and_errors_are_not_kept(tmp_path: Path, counted: list[Path]) -> None:
    p = _png(tmp_path / "a.png", 40)
    images.read_rgb_panorama(p)
    with pytest.raises(ValueError, match="larger than"):
        images.read_rgb_panorama(p, max_width=64)  # refused by the reader, not answered from the cache
    with pytest.raises(ValueError, match="larger than"):
        images.read_rgb_panorama(p, max_width=64)
    assert len(counted) == 3 and len(images.DECODED) == 1


def test_the_cache_keeps_at_most_its_bytes_least_recently_read_out_first(tmp_path: Path) -> None:
    arrays = {name: np.full((8, 16, 3), i, np.uint8) for i, name in enumerate("abc")}
    paths = {name: _png(tmp_path / f"{name}.png", 1) for name in arrays}
    cache = DecodeCache(max_bytes=2 * arrays["a"].nbytes)
    calls: list[str] = []

    def reader(name: str):  # type: ignore[no-untyped-def]
        return lambda: calls.append(name) or arrays[name].copy()

    for name in "abab":
        cache.read(paths[name], None, reader(name))
    assert calls == ["a", "b"] and cache.nbytes == 2 * arrays["a"].nbytes
    cache.read(paths["c"], None, reader("c"))  # a is the least recently read: it goes
    cache.read(paths["b"], None, reader("b"))
    cache.read(paths["a"], None, reader("a"))
    assert calls == ["a", "b", "c", "a"] and len(cache) == 2 and cache.nbytes <= cache.max_bytes
    big = DecodeCache(max_bytes=10)
    big.read(paths["a"], None, reader("a"))
    assert len(big) == 0  # larger than the whole cache: never kept


def test_no_file_no_cache(tmp_path: Path) -> None:
    assert file_identity(tmp_path / "missing.png") is None
    assert file_identity(tmp_path) is None  # a folder
    cache = DecodeCache()
    out = cache.read(tmp_path / "missing.png", None, lambda: np.zeros(3, np.uint8))
    assert out.shape == (3,) and len(cache) == 0
    with pytest.raises(ValueError, match="max_bytes"):
        DecodeCache(max_bytes=-1)
