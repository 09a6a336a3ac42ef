"""The project's exception tree.

Everything the project raises on purpose derives from :class:`PqlfError`.
Bad arguments raise :class:`ValueError` (or a subclass of both). Inside the
100 ms loop nothing raises: bad frames are counted and the controller stops.
"""

from __future__ import annotations


class PqlfError(Exception):
    """Base of every error raised on purpose by pqlf."""


class FrameError(PqlfError, ValueError):
    """A frame failed its checks (length, checksum, counter, range, field).

    ``reason`` is a short stable key (``"checksum"``, ``"dlc"``, ``"truncated"``,
    ``"garbage"``, ``"range"``, ``"non_finite"``, ...) that links count under.
    """

    def __init__(self, reason: str, detail: str = "") -> None:
        super().__init__(f"{reason}: {detail}" if detail else reason)
        self.reason = reason


class LinkError(PqlfError, OSError):
    """A link could not be opened, read or written."""


class ModelError(PqlfError, ValueError):
    """A model file is missing, malformed or inconsistent."""


class ExportError(PqlfError):
    """An artefact could not be generated, built or verified."""


class KeyFileError(PqlfError, ValueError):
    """A key file is unusable: not a regular file, readable by others, or not exactly one key long.

    The message names the file, its mode or its length; never a byte of the key.
    """
