"""Typed exceptions of the bag layer.

Every error raised on purpose by ``rbt_bag`` derives from :class:`BagError`, so callers (the
recorder, the offline tools) can catch the family at their boundary and report a clear message.
"""

from __future__ import annotations


class BagError(Exception):
    """Base class of all rbt_bag errors."""


class BagExistsError(BagError, FileExistsError):
    """The output bag (directory or file) already exists; bags are never overwritten."""


class BagPathError(BagError, OSError):
    """The bag path cannot be created or written (permissions, read-only file system, ...)."""


class BagWriteError(BagError, OSError):
    """Writing to an open bag failed; the bag may be incomplete (use ``recover``)."""


class DiskFullError(BagWriteError):
    """The file system ran out of space (ENOSPC/EDQUOT) while writing a bag."""


class BagClosedError(BagError):
    """An operation was attempted on a bag writer that is already closed or failed."""


class TopicError(BagError, KeyError):
    """Unknown topic, or a topic added twice with a different type."""

    def __str__(self) -> str:  # KeyError quotes its message; keep it readable
        return str(self.args[0]) if self.args else ""


class UnknownTypeError(BagError, KeyError):
    """A message type has no definition in the type store (install it or add its .msg)."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else ""


class BagFormatError(BagError, ValueError):
    """The input is not a readable rosbag2/MCAP bag (missing files, bad records, wrong profile)."""


class QosError(BagError, ValueError):
    """A QoS profile description is malformed (unknown policy name or value)."""


class SchemaError(BagError, ValueError):
    """A topic's stored schema cannot decode its messages (foreign, empty or unparseable); the
    message names the topic, the type and the problem. The bag itself is fine."""


class SchemaWarning(UserWarning):
    """A topic was skipped because its stored schema cannot decode it (names topic, type, problem)."""
