"""Arrays to and from ``.npz`` bytes, data only (docs/model.md §2): no pickles either way.

Written by hand (``zipfile`` + ``numpy.lib.format``) rather than ``np.savez`` so that any
array name works (``np.savez`` takes names as keyword arguments, so ``"file"`` would clash),
object arrays are refused at write time, and the bytes are a function of the arrays alone
(fixed zip timestamps, no compression): the same state gives the same file and checksum.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Mapping

import numpy as np

from .errors import fail

_EPOCH_1980 = (1980, 1, 1, 0, 0, 0)
_KINDS = frozenset("biufcUSMm")  # bool, ints, floats, complex, strings, datetimes


def check_arrays(arrays: Mapping[str, object], path: object) -> dict[str, np.ndarray]:
    """Plain numpy arrays keyed by safe names, or :class:`StoreError`."""
    out: dict[str, np.ndarray] = {}
    for name, value in arrays.items():
        if (
            not isinstance(name, str)
            or not name
            or name.startswith("/")
            or "\\" in name
            or ".." in name.split("/")
        ):
            raise fail(path, f"bad array name {name!r}")
        a = np.asarray(value)
        if a.dtype.kind not in _KINDS or a.dtype.hasobject:
            raise fail(path, f"array {name!r} has dtype {a.dtype}; only plain data can be stored")
        out[name] = a
    return out


def to_bytes(arrays: Mapping[str, np.ndarray]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED, allowZip64=True) as zf:
        for name, a in arrays.items():
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_EPOCH_1980)
            with zf.open(info, "w", force_zip64=True) as f:
                np.lib.format.write_array(f, np.asarray(a), allow_pickle=False)
    return buf.getvalue()


def from_bytes(data: bytes, path: object) -> dict[str, np.ndarray]:
    """The arrays of an ``.npz``; a damaged or pickled one -> :class:`StoreError`."""
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as e:
        raise fail(path, f"corrupt or truncated .npz ({type(e).__name__}: {e})") from e


def describe(arrays: Mapping[str, np.ndarray]) -> dict[str, dict]:
    """``{name: {"dtype", "shape"}}``: recorded beside the checksum and checked on load."""
    return {n: {"dtype": a.dtype.str, "shape": list(a.shape)} for n, a in arrays.items()}


def check_described(arrays: Mapping[str, np.ndarray], want: Mapping, path: object) -> None:
    if sorted(arrays) != sorted(want):
        raise fail(path, f"holds arrays {sorted(arrays)}, its record lists {sorted(want)}")
    for name, a in arrays.items():
        d = want[name]
        if a.dtype.str != d.get("dtype") or list(a.shape) != d.get("shape"):
            raise fail(
                path,
                f"array {name!r} is {a.dtype.str}{list(a.shape)}, "
                f"its record says {d.get('dtype')}{d.get('shape')}",
            )
