"""The root of hcce's errors: bad input, as opposed to a bug.

Every package's errors derive from :class:`HcceError` (a malformed experiment, an unknown
agent, a corrupt checkpoint, a refused request): its message is one line that names the file,
field or argument, and the command line prints exactly that. Any other exception is a bug in
hcce and shows as one. It is a ``ValueError``, so code that caught those keeps working.
"""

from __future__ import annotations


class HcceError(ValueError):
    """Input hcce cannot use; the message says what and where, in one line."""
