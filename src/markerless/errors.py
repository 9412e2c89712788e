"""The project's own error types.

Every problem with user input is raised as :class:`InputError`, whose message
names the file, camera, frame and field involved, so that a user can find and
fix the offending input without reading a traceback. Input that can be used
but looks wrong (a calibration with an unusual geometry, a damaged image that
the tracker does not need) gives an :class:`InputWarning` worded the same way
(:func:`warn_input`); ``markerless``'s commands print each as one
``warning:`` line.
"""

from __future__ import annotations

import warnings
from pathlib import Path


class MarkerlessError(Exception):
    """Base class of every error raised on purpose by markerless."""


class InputError(MarkerlessError, ValueError):
    """Bad or incomplete input: a file, a camera, a frame or a field is wrong.

    Parameters
    ----------
    message:
        What is wrong, in plain words.
    path, camera, frame, field:
        Where it is wrong; each given part is prefixed to the message.

    Attributes
    ----------
    message:
        What is wrong, without where (to raise it again for another place).
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | Path | None = None,
        camera: str | None = None,
        frame: int | None = None,
        field: str | None = None,
    ) -> None:
        self.message = message
        self.path = None if path is None else Path(path)
        self.camera = camera
        self.frame = frame
        self.field = field
        super().__init__(located(message, path=path, camera=camera, frame=frame, field=field))


class InputWarning(UserWarning):
    """Input that can be used but looks wrong, or of which a part is lost; the message says where."""


def located(message: str, *, path: str | Path | None = None, camera: str | None = None,
            frame: int | None = None, field: str | None = None) -> str:
    """``message`` prefixed with where it applies: ``"SEQ/x.toml, camera 'C1', frame 3, field 'f': message"``."""
    where = []
    if path is not None:
        where.append(str(path))
    if camera is not None:
        where.append(f"camera {camera!r}")
    if frame is not None:
        where.append(f"frame {frame}")
    if field is not None:
        where.append(f"field {field!r}")
    prefix = ", ".join(where)
    return f"{prefix}: {message}" if prefix else message


def warn_input(message: str, *, category: type[Warning] = InputWarning, stacklevel: int = 2,
               **where: str | Path | int | None) -> None:
    """Issue an :class:`InputWarning` (or ``category``) worded like an :class:`InputError`."""
    warnings.warn(located(message, **where), category, stacklevel=stacklevel + 1)


def show_value(value, limit: int = 80) -> str:
    """Short text of a value for an error message (``repr``, cut to ``limit`` characters)."""
    try:
        text = repr(value)
    except ValueError:  # an integer of more than 4300 digits
        text = "<too long to print>"
    return text if len(text) <= limit else text[: limit - 3] + "..."
