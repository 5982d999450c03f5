"""The run store (docs/model.md §8): run directories, atomic checkpoints, metrics, champions.

Generic over what is stored (arrays and JSON), with :mod:`.ecosystem` binding it to the coevo
engine. Data only (docs/model.md §2): ``.npz`` (loaded with ``allow_pickle=False``), JSON, TOML,
SQLite. Every write is atomic (temp file, fsync, rename); every failure is a one-line
:class:`StoreError` naming the file. See ``docs/store.md``.

::

    from hcce import store

    with store.RunDir.create("runs/wm-ss", config_text, "wm-ss", seed=7, resume=True) as run:
        state, _ = evolve(engine, evaluate, 70, run=run)    # hcce.experiments.loop
        store.save_coevo_champion(run, coevo.select_champion(engine, state, evaluate), model)
        run.finish({"best_score": state.best_score})

    champ = store.load_champion("runs/wm-ss")        # or a file, or a shipped name
    with store.RunDir.open("runs/wm-ss") as run:
        best = run.metrics().species("top")["best"]
"""

from .champion import (
    ALIASES,
    SHIPPED,
    ChampionFile,
    champion_path,
    load_champion,
    save_champion,
    shipped_champions,
)
from .checkpoints import Checkpoint, Checkpoints, KeepPolicy
from .ecosystem import (
    champion_data,
    load_state,
    log_rows,
    record_epoch,
    resume_point,
    save_coevo_champion,
    save_state,
)
from .errors import StoreError
from .metrics import Metrics
from .rundir import RunDir, latest_build, latest_env, same_config

__all__ = [
    "ALIASES",
    "SHIPPED",
    "ChampionFile",
    "Checkpoint",
    "Checkpoints",
    "KeepPolicy",
    "Metrics",
    "RunDir",
    "StoreError",
    "champion_data",
    "champion_path",
    "latest_build",
    "latest_env",
    "load_champion",
    "load_state",
    "log_rows",
    "record_epoch",
    "resume_point",
    "same_config",
    "save_champion",
    "save_coevo_champion",
    "save_state",
    "shipped_champions",
]
