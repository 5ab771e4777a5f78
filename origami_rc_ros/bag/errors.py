"""Errors of the bag subpackage: plain exception classes, each message says what to do."""

from __future__ import annotations

from ..errors import OrigamiError

__all__ = ['BagError', 'BagNotFoundError', 'BagExistsError', 'BagIncompleteError',
           'ForeignFileError', 'BagWriteError', 'BagDamagedError']


class BagError(OrigamiError):
    """Any problem with a bag."""


class BagNotFoundError(BagError):
    """The path does not exist."""


class BagExistsError(BagError):
    """A recording would overwrite an existing path."""


class BagIncompleteError(BagError):
    """The bag was not closed (recorder killed): no metadata.yaml or no MCAP summary."""


class ForeignFileError(BagError):
    """The path is neither a rosbag2 bag nor an MCAP file."""


class BagWriteError(BagError):
    """Writing failed (a full disk, a file size limit, an I/O error): the bag holds what was
    flushed before, readable after ``origami-rc bag recover``."""


class BagDamagedError(BagError):
    """A CRC or a record of the file does not match what was written: bytes were altered
    (``origami-rc bag recover`` keeps every chunk whose CRC checks out and says what it
    dropped)."""
