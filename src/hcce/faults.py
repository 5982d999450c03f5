"""Deterministic kill points for the fault-injection tests (docs/store.md, "Faults").

A process started with ``HCCE_FAULT=NAME`` (or ``NAME@K``) kills itself with SIGKILL the first
time it reaches the point ``NAME`` (with ``K``: the point reached for epoch ``K``), so a test
hits the window it means every time instead of racing a timer on a loaded machine. The
points, in the order a run meets them:

=================  ===================================================================
``run-json``       the run's config.toml is written, its run.json (the mark that makes
                   the directory a run) is not
``compile``        the run exists and the evaluator is built; the first epoch (where JAX
                   compiles) has not returned
``metrics@K``      epoch K's metrics rows are committed, its checkpoint is not written
``npz-temp@K``     checkpoint K's .npz is written to its temp file, not yet renamed
``npz-record@K``   checkpoint K's .npz is in place, its record (the commit mark) is not
``champion``       the champion's .npz is in place, its sealed .json is not
``finish``         summary.json is written, run.json does not yet say "finished"
=================  ===================================================================

Unset (always, outside tests) a point costs one dictionary lookup.
"""

from __future__ import annotations

import os
import signal

ENV = "HCCE_FAULT"
POINTS = ("run-json", "compile", "metrics", "npz-temp", "npz-record", "champion", "finish")


def point(name: str, epoch: int | None = None) -> None:
    """Kill this process now if ``HCCE_FAULT`` names this point (and epoch)."""
    want = os.environ.get(ENV)
    if not want:
        return
    wanted, _, at = want.partition("@")
    if wanted != name or (at and (epoch is None or at != str(int(epoch)))):
        return
    os.kill(os.getpid(), signal.SIGKILL)
