"""Errors and warnings that reach the user.

Every error the user can cause is an :class:`InputError`: its message names the
file, field or value at fault and what to do about it, and the CLI turns it into
one line on stderr and exit status 2. Anything else that escapes is a bug
(exit status 1).
"""

from __future__ import annotations

__all__ = ["EnvyDepthError", "InputError", "AnnotationError", "ProbeError",
           "EnvyDepthWarning"]


class EnvyDepthError(Exception):
    """Base class of the package's own exceptions."""


class InputError(EnvyDepthError, ValueError):
    """Bad input from the user: a file, a field or a value.

    Parameters
    ----------
    message : str
        What is wrong and what to do; should name the value found.
    where : str, optional
        The file path or field path at fault; prefixed to the message.
    """

    def __init__(self, message: str, where: str | None = None):
        self.where = where
        self.detail = message
        super().__init__(f"{where}: {message}" if where else message)


class AnnotationError(InputError):
    """The annotation document is malformed; ``where`` is the field path."""


class ProbeError(InputError):
    """The probe image cannot be used; ``where`` is the file path."""


class EnvyDepthWarning(UserWarning):
    """Something was answerable but the user should know (clamped pixels,
    an empty selection, rays that missed their primitive)."""
