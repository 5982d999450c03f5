"""Checkpoints: bit-identical round trips, commit-by-record, corruption refused by name."""

from __future__ import annotations

import json

import numpy as np
import pytest

from hcce.store import Checkpoints, KeepPolicy, StoreError


def _arrays(rng: np.random.Generator) -> dict[str, np.ndarray]:
    return {
        "population/A": rng.random((7, 3)),
        "population/G1": rng.integers(0, 9, size=(5, 2)),
        "file": np.arange(4, dtype=np.int32),  # a name np.savez could not take
        "best_score": np.array(np.nan),
        "flags": np.array([True, False]),
        "f32": rng.random(6).astype(np.float32)[::2],  # non-contiguous view
        "names": np.array(["PFC", "PM"]),
        "empty": np.zeros((0, 4)),
    }


def _assert_same(a: dict, b: dict) -> None:
    assert list(a) == list(b)
    for k in a:
        assert a[k].dtype == b[k].dtype and a[k].shape == b[k].shape, k
        assert a[k].tobytes() == np.ascontiguousarray(b[k]).tobytes(), k


def test_round_trip_is_bit_identical(tmp_path, rng) -> None:
    ck = Checkpoints(tmp_path / "ck")
    arrays = _arrays(rng)
    meta = {"seed": 3, "epoch": 12, "species": [{"name": "A", "size": 7}], "x": 0.1 + 0.2}
    path = ck.save(12, arrays, meta)
    assert path.name == "epoch_000012.npz" and (tmp_path / "ck" / "epoch_000012.json").is_file()
    got = ck.load(12)
    _assert_same(arrays, got.arrays)
    assert got.meta == meta and got.epoch == 12 and got.path == path
    assert got.record["hcce_version"] and len(got.record["sha256"]) == 64
    # the bytes are a function of the arrays alone: saving again gives the same checksum
    ck.save(13, arrays, meta)
    assert ck.read_record(13)["sha256"] == ck.read_record(12)["sha256"]
    assert ck.epochs() == [12, 13] and ck.latest() == 13


def test_npz_is_plain_numpy_without_pickle(tmp_path, rng) -> None:
    ck = Checkpoints(tmp_path)
    ck.save(1, {"a": rng.random(3)}, {})
    with np.load(tmp_path / "epoch_000001.npz", allow_pickle=False) as z:
        assert z.files == ["a"]


def test_uncommitted_npz_does_not_count(tmp_path, rng) -> None:
    """An .npz without its record is an epoch a kill interrupted: ignored, then replaced."""
    ck = Checkpoints(tmp_path)
    ck.save(1, {"a": rng.random(3)}, {})
    ck.save(2, {"a": rng.random(3)}, {})
    ck.record_path(2).unlink()
    assert ck.epochs() == [1] and ck.latest() == 1
    ck.save(2, {"a": np.ones(3)}, {"again": True})
    assert ck.load(2).meta == {"again": True}


def test_resaving_an_epoch_withdraws_its_record_first(tmp_path, monkeypatch) -> None:
    from hcce.store import atomic

    ck = Checkpoints(tmp_path)
    ck.save(4, {"a": np.zeros(2)}, {})
    real = atomic.write_bytes

    def crash(path, data, **kw):
        real(path, data, **kw)
        raise KeyboardInterrupt  # "killed" after the new .npz, before its record

    monkeypatch.setattr(atomic, "write_bytes", crash)
    with pytest.raises(KeyboardInterrupt):
        ck.save(4, {"a": np.ones(2)}, {})
    assert ck.epochs() == []  # old record gone, new not written: no old/new mix


@pytest.mark.parametrize("damage", ["truncate", "flip", "delete"])
def test_damaged_latest_is_refused_by_name(tmp_path, rng, damage) -> None:
    ck = Checkpoints(tmp_path)
    for e in (1, 2, 3):
        ck.save(e, _arrays(rng), {"e": e})
    npz = ck.npz_path(3)
    data = npz.read_bytes()
    if damage == "truncate":
        npz.write_bytes(data[: len(data) // 2])
    elif damage == "flip":
        i = len(data) // 2  # one bit; the checksum is checked before the zip is parsed
        npz.write_bytes(data[:i] + bytes([data[i] ^ 0x01]) + data[i + 1 :])
    else:
        npz.unlink()
    for call in (ck.latest, ck.load_latest, lambda: ck.load(3)):
        with pytest.raises(StoreError, match=r"epoch_000003\.npz") as err:
            call()
        assert "\n" not in str(err.value)
    assert "truncated or corrupted" in str(err.value) or "missing" in str(err.value)
    ck.load(2)  # the earlier one is intact, but only an explicit load reaches it


@pytest.mark.parametrize("damage", ["flip_digit", "garbage", "version"])
def test_damaged_record_is_refused_by_name(tmp_path, damage) -> None:
    ck = Checkpoints(tmp_path)
    ck.save(7, {"a": np.zeros(2)}, {"epoch": 7, "score": 0.25})
    rec = ck.record_path(7)
    text = rec.read_text()
    if damage == "flip_digit":  # still valid JSON, but the seal no longer matches
        text = text.replace("0.25", "0.35")
    elif damage == "garbage":
        text = text[:40]
    else:
        obj = json.loads(text)
        obj["format_version"] = 99
        from hcce.store.atomic import seal

        text = json.dumps(seal(obj))
    rec.write_text(text)
    with pytest.raises(StoreError, match=r"epoch_000007\.json") as err:
        ck.latest()
    if damage == "version":
        assert "format version 99" in str(err.value)


def test_keep_policy(tmp_path) -> None:
    ck = Checkpoints(tmp_path, KeepPolicy(last=3, every=10))
    for e in range(1, 26):
        ck.save(e, {"a": np.full(2, e)}, {})
    assert ck.epochs() == [10, 20, 23, 24, 25]
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(
        f"epoch_{e:06d}.{x}" for e in (10, 20, 23, 24, 25) for x in ("npz", "json")
    )
    assert KeepPolicy().keep([1, 2, 3]) == {1, 2, 3}
    assert KeepPolicy(last=1).keep([4, 9, 2]) == {9}
    with pytest.raises(StoreError, match="last must be a positive integer"):
        KeepPolicy(last=0)


def test_bad_input_is_refused_before_writing(tmp_path) -> None:
    ck = Checkpoints(tmp_path)
    with pytest.raises(StoreError, match="dtype object"):
        ck.save(1, {"a": np.array([{"x": 1}], dtype=object)}, {})
    with pytest.raises(StoreError, match="not plain JSON"):
        ck.save(1, {"a": np.zeros(1)}, {"x": float("nan")})
    with pytest.raises(StoreError, match="not plain JSON"):
        ck.save(1, {"a": np.zeros(1)}, {"x": object()})
    with pytest.raises(StoreError, match="bad array name"):
        ck.save(1, {"../x": np.zeros(1)}, {})
    with pytest.raises(StoreError, match="integer >= 0"):
        ck.save(-1, {"a": np.zeros(1)}, {})
    assert list(tmp_path.iterdir()) == []


def test_temp_files_are_swept(tmp_path) -> None:
    from hcce.store import atomic

    (tmp_path / ".epoch_000001.npz.tmp.123.abcd").write_bytes(b"half")
    (tmp_path / "keep.txt").write_text("x")
    assert [p.name for p in atomic.sweep_temp_files(tmp_path)] == [".epoch_000001.npz.tmp.123.abcd"]
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]
