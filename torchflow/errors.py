"""The error torchflow raises for a user's mistake: a bad argument, file, setting or scene.

`UserError` is a `ValueError`, so `except ValueError` keeps working; its message names the argument
(or file, or key path) and the value received. The command line reports a `UserError`, and only it, as
one line on stderr with exit status 2; anything else is a bug in torchflow and keeps its traceback.
`MissingFileError` is also a `FileNotFoundError`.
"""

from __future__ import annotations

__all__ = ["MissingFileError", "UserError"]


class UserError(ValueError):
    """A mistake in what torchflow was given; the message says what and how to mend it."""


class MissingFileError(FileNotFoundError, UserError):
    """A file or folder torchflow was pointed at does not exist."""
