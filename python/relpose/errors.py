"""The exceptions relpose raises.

Every class derives from :class:`RelposeError` and also from the builtin that matches, so
``except ValueError`` and ``except FileNotFoundError`` work as a Python user expects.
"""


class RelposeError(Exception):
    """Base class of every relpose error."""


class CheckpointError(RelposeError, ValueError):
    """A training checkpoint holds something other than plain data and tensors (refused unread)."""


class DatasetError(RelposeError, ValueError):
    """A dataset file is malformed (the message names the file and line)."""


class DatasetNotFoundError(DatasetError, FileNotFoundError):
    """A dataset file or folder is missing."""


class RelposeFileNotFoundError(RelposeError, FileNotFoundError):
    """A file relpose was asked to read does not exist."""


class GeometryError(RelposeError, ValueError):
    """A pose, camera or vector is degenerate or not finite."""


class MetricsError(RelposeError, ValueError):
    """Errors could not be computed or summarised (empty input, invalid angle)."""


class PairsError(RelposeError, ValueError):
    """Pairs could not be generated (bad threshold, missing depth range)."""


class RecordsError(RelposeError, ValueError):
    """A pair list or estimates file is malformed (the message names the file and row)."""


class ImageError(RelposeError, ValueError):
    """An image could not be decoded or has an unsupported shape or dtype."""


class ModelError(RelposeError, RuntimeError):
    """A model could not be loaded or run."""


class SynthError(RelposeError, ValueError):
    """A synthetic scene could not be generated."""


__all__ = [
    "CheckpointError",
    "DatasetError",
    "DatasetNotFoundError",
    "GeometryError",
    "ImageError",
    "MetricsError",
    "ModelError",
    "PairsError",
    "RecordsError",
    "RelposeError",
    "RelposeFileNotFoundError",
    "SynthError",
]
