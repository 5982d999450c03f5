"""The one error of the evaluation backends (a ValueError: the CLI prints it as one line)."""

from __future__ import annotations

from hcce.errors import HcceError


class BackendError(HcceError):
    """A backend cannot start or cannot finish: bad address, missing extra, version skew."""
