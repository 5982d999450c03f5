"""Champion files (docs/model.md §6, §8): a run's chosen assembly, portable and data only.

A champion ``NAME`` is two files side by side:

* ``NAME.npz``: one array per species (PS genomes float64, CG ID rows int64), data only;
* ``NAME.json`` (written last, checksummed like a checkpoint record): format version, hcce
  version and commit, seed, experiment, the model spec (TOML text, or a JSON object), the
  re-evaluation numbers, the IDs, free-form meta, and the ``.npz``'s size and SHA-256.

:func:`champion_path` resolves what a user types after ``hcce replay``: a champion file
(``.npz`` or ``.json``, or the path without suffix), a run directory (its ``champion.npz``), or
the name of a champion shipped in the package (``hcce/champions/NAME.npz``, read through
:mod:`importlib.resources`, so it works from a wheel).
"""

from __future__ import annotations

import json
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from importlib import resources
from importlib.resources.abc import Traversable
from pathlib import Path
from typing import NoReturn

import numpy as np

from .. import faults
from . import atomic, npzio
from .errors import StoreError, fail
from .provenance import now, provenance
from .rundir import CHAMPION, RUN_JSON, RunDir

FORMAT = "hcce.champion"
FORMAT_VERSION = 1
PACKAGE_DIR = "champions"
Location = Path | Traversable


@dataclass(frozen=True, eq=False)
class ChampionFile:
    """A loaded champion: genomes exactly as saved, its model spec, its whole record."""

    genomes: dict[str, np.ndarray]
    model: str | dict  # TOML text, or the JSON object it was saved as
    record: dict
    source: str

    @property
    def seed(self) -> int:
        return int(self.record["seed"])

    @property
    def experiment(self) -> str:
        return str(self.record["experiment"])

    @property
    def reevaluation(self) -> dict:
        return dict(self.record.get("reevaluation") or {})

    @property
    def ids(self) -> dict[str, int]:
        return dict(self.record.get("ids") or {})

    @property
    def meta(self) -> dict:
        return dict(self.record.get("meta") or {})

    def model_spec(self) -> dict:
        """The model spec as a dict (TOML parsed)."""
        return tomllib.loads(self.model) if isinstance(self.model, str) else dict(self.model)


def _model_block(model: object, where: Path) -> dict:
    if isinstance(model, str):
        try:
            tomllib.loads(model)
        except tomllib.TOMLDecodeError as e:
            raise fail(where, f"model spec is malformed TOML: {e}") from e
        return {"format": "toml", "text": model}
    if isinstance(model, Mapping):
        return {"format": "json", "spec": dict(model)}
    raise fail(where, f"model spec must be TOML text or a dict, got {type(model).__name__}")


def save_champion(
    target: str | Path | RunDir,
    genomes: Mapping[str, object],
    model: str | Mapping,
    *,
    seed: int | None = None,
    experiment: str | None = None,
    reevaluation: Mapping | None = None,
    ids: Mapping[str, int] | None = None,
    meta: Mapping | None = None,
) -> Path:
    """Write a champion; returns its ``.npz`` path.

    ``target``: an open writable :class:`RunDir` (its ``champion.npz``; ``seed`` and
    ``experiment`` default to the run's), a directory (``DIR/champion.npz``; refused if it
    holds a finished run), or a file path ``NAME.npz``.
    """
    if isinstance(target, RunDir):
        target._check_writable()
        seed = target.seed if seed is None else seed
        experiment = target.name if experiment is None else experiment
        npz = target.champion_path
    else:
        p = Path(target)
        if p.is_dir():
            if (p / RUN_JSON).is_file() and RunDir.open(p).status == "finished":
                raise fail(p, "holds a finished run; refusing to change its champion")
            npz = p / CHAMPION
        elif p.suffix == ".npz":
            npz = p
        else:
            raise fail(p, "champion path must be a directory or end in .npz")
    if seed is None or experiment is None:
        raise fail(npz, "a champion needs its seed and experiment name")
    arrays = npzio.check_arrays(genomes, npz)
    if not arrays:
        raise fail(npz, "a champion needs at least one genome")
    record = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        **provenance(),
        "created": now(),
        "seed": int(seed),
        "experiment": str(experiment),
        "model": _model_block(model, npz),
        "reevaluation": dict(reevaluation or {}),
        "ids": {str(k): int(v) for k, v in (ids or {}).items()},
        "meta": dict(meta or {}),
    }
    json_path = npz.with_suffix(".json")
    atomic.dumps(record, json_path)  # refuse un-JSON-able meta before writing anything
    try:
        npz.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise fail(npz.parent, f"cannot create directory ({e.strerror or e})") from e
    if json_path.exists():  # withdraw the old record first (see checkpoints.save)
        json_path.unlink()
    data = npzio.to_bytes(arrays)
    atomic.write_bytes(npz, data)
    faults.point("champion")
    record.update(file=npz.name, size=len(data), sha256=atomic.sha256(data))
    record["arrays"] = npzio.describe(arrays)
    atomic.write_json(json_path, atomic.seal(record))
    return npz


SHIPPED = "shipped:"  # prefix naming a shipped champion explicitly
# Older names of shipped champions -> the name they are shipped under now (a champion is named
# after the experiment that made it).
ALIASES = {"redesign": "redesign-pm-t12"}


def _package_dir() -> Traversable:
    return resources.files("hcce").joinpath(PACKAGE_DIR)


def shipped_champions() -> list[str]:
    """Names of the champions shipped in the package (``hcce/champions/*.npz``)."""
    d = _package_dir()
    if not d.is_dir():
        return []
    return sorted(p.name[:-4] for p in d.iterdir() if p.name.endswith(".npz"))


def shipped_name(name: str) -> str | None:
    """The shipped champion a name means (an alias resolved), or None."""
    name = ALIASES.get(name, name)
    return name if name and _package_dir().joinpath(name + ".npz").is_file() else None


def _locate(name_or_path: str | Path) -> tuple[Location, str]:
    """(directory, stem) of a champion; ``shipped:NAME`` is the shipped one even where a file
    or directory of that name is at hand, and a bare name that is both refuses to guess."""
    text = str(name_or_path)
    if text.startswith(SHIPPED):
        name = shipped_name(text[len(SHIPPED) :])
        if name:
            return _package_dir(), name
        return _locate_failed(text[len(SHIPPED) :] or text)
    p = Path(name_or_path)
    bare = "/" not in text and "\\" not in text and p.suffix not in (".npz", ".json")
    if bare and shipped_name(text) and (p.exists() or p.with_name(p.name + ".npz").is_file()):
        raise StoreError(
            f"{text!r} is both ./{text} and a shipped champion: name ./{text} or shipped:{text}"
        )
    if p.is_dir():
        if not (p / CHAMPION).exists():
            what = "run has no champion yet" if (p / RUN_JSON).is_file() else "no champion.npz"
            raise fail(p, f"{what} (looked for {CHAMPION})")
        return p, CHAMPION[:-4]
    if p.is_file():
        if p.suffix not in (".npz", ".json"):
            raise fail(p, "a champion file ends in .npz or .json")
        return p.parent, p.stem
    if p.with_name(p.name + ".npz").is_file():
        return p.parent, p.name
    if p.suffix in (".npz", ".json") or "/" in text or "\\" in text or text in ("", ".", ".."):
        raise fail(p, "no such champion file or run directory")
    name = shipped_name(text)
    if name:
        return _package_dir(), name
    return _locate_failed(text)


def _locate_failed(text: str) -> NoReturn:
    shipped = shipped_champions()
    raise StoreError(
        f"{text}: no champion file, run directory or shipped champion of that name "
        f"(shipped: {', '.join(shipped) if shipped else 'none'})"
    )


def champion_path(name_or_path: str | Path) -> Location:
    """The ``.npz`` of a champion file, a run directory's champion, or a shipped champion
    (a :class:`pathlib.Path` unless the package is imported from a zip)."""
    d, stem = _locate(name_or_path)
    return d.joinpath(stem + ".npz")


def _read(loc: Location, what: str) -> bytes:
    try:
        return loc.read_bytes()
    except FileNotFoundError as e:
        raise fail(loc, f"{what} is missing") from e
    except OSError as e:
        raise fail(loc, f"cannot read {what} ({e.strerror or e})") from e


def load_champion(name_or_path: str | Path) -> ChampionFile:
    """Load and validate a champion (see :func:`champion_path` for what is accepted)."""
    d, stem = _locate(name_or_path)
    npz, rec_path = d.joinpath(stem + ".npz"), d.joinpath(stem + ".json")
    raw = _read(rec_path, "champion record")
    try:
        record = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise fail(rec_path, f"corrupt champion record ({e})") from e
    if not isinstance(record, dict):
        raise fail(rec_path, "corrupt champion record: expected a JSON object")
    record = atomic.check_seal(record, rec_path, "champion record")  # type: ignore[arg-type]
    if record.get("format") != FORMAT:
        raise fail(rec_path, f"not a champion record (format {record.get('format')!r})")
    if record.get("format_version") != FORMAT_VERSION:
        raise fail(
            rec_path,
            f"champion format version {record.get('format_version')!r}, this hcce reads "
            f"version {FORMAT_VERSION}",
        )
    data = _read(npz, "champion genomes")
    if len(data) != record.get("size") or atomic.sha256(data) != record.get("sha256"):
        raise fail(npz, "checksum mismatch: the champion file is truncated or corrupted")
    genomes = npzio.from_bytes(data, npz)
    npzio.check_described(genomes, record.get("arrays", {}), npz)
    for a in genomes.values():
        a.setflags(write=False)
    block = record.get("model") or {}
    model = block.get("text") if block.get("format") == "toml" else block.get("spec")
    if model is None:
        raise fail(rec_path, "champion record has no model spec")
    # a shipped champion is named as the user can name it again, not by its install path
    shipped = not isinstance(d, Path) or Path(str(d)) == Path(str(_package_dir()))
    return ChampionFile(genomes, model, record, f"{SHIPPED}{stem}" if shipped else str(npz))
