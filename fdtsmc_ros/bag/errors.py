"""Exceptions of the bag layer: one class per failure a user can act on.

The CLI catches :class:`BagError` and prints its message, so every message names the file
and says what happened and, where there is one, what to do next. :class:`ClosedOnExit` is
here too: the one rule for which error a ``with`` block over a reader or writer reports.
"""

from __future__ import annotations

from types import TracebackType
from typing import Self


class BagError(Exception):
    """Base class: anything wrong with writing or reading a bag."""


class BagExistsError(BagError):
    """The output bag directory exists and is not empty (never overwrite a recording)."""


class BagPathError(BagError):
    """The bag path cannot be created, written or opened (permissions, not a directory...)."""


class DiskFullError(BagError):
    """The disk filled up while writing (ENOSPC); data up to the last chunk is on disk."""


class BagWriteError(BagError):
    """Another I/O failure while writing, or a misuse such as writing to an unknown topic."""


class CorruptBagError(BagError):
    """A file is not MCAP, or is damaged beyond what can be skipped."""


class UnsupportedEncodingError(BagError):
    """A topic's schema or message encoding is not ros2msg/ros2idl + cdr."""


class MissingTopicError(BagError):
    """Requested topics are not in the bag."""


class ClosedOnExit:
    """Base of the bag's reader and writer: a ``with`` block closes it.

    One rule for both: a BagError from close() is raised when the block ended normally, and
    dropped when the block is already raising, so the block's own error is the one reported.
    """

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if exc_type is None:
            self.close()
            return
        try:
            self.close()
        except BagError:
            pass
