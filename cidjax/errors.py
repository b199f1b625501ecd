"""The error type of bad user input (a flag, a config file, a data or weights file).

`UserError` is a `ValueError`, so code that catches `ValueError` keeps working; the
`cidjax` CLI prints it as one line `cidjax <command>: error: <message>` and exits 2,
while any other exception is a bug and shows its traceback. Messages name the field
and what is allowed.
"""

from __future__ import annotations


class UserError(ValueError):
    """Bad input from the user: the message names the field and the allowed values."""


class UserFileNotFoundError(UserError, FileNotFoundError):
    """A file or folder the user named does not exist (also a `FileNotFoundError`)."""


__all__ = ["UserError", "UserFileNotFoundError"]
