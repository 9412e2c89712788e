"""The project's own error types.

Every problem with user input is raised as :class:`InputError`, whose message
names the file, camera, frame and field involved, so that a user can find and
fix the offending input without reading a traceback.
"""

from __future__ import annotations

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
        super().__init__(f"{prefix}: {message}" if prefix else message)


def show_value(value, limit: int = 80) -> str:
    """Short text of a value for an error message (``repr``, cut to ``limit`` characters)."""
    try:
        text = repr(value)
    except ValueError:  # an integer of more than 4300 digits
        text = "<too long to print>"
    return text if len(text) <= limit else text[: limit - 3] + "..."
