"""The exceptions relpose raises.

Every class derives from :class:`RelposeError` and also from the builtin that matches, so
``except ValueError`` and ``except FileNotFoundError`` work as a Python user expects. The
classes are created by the compiled core (``relpose._relpose``), which raises them; this
module is where they are named.
"""

from relpose._relpose import (
    CheckpointError,
    DatasetError,
    DatasetNotFoundError,
    GeometryError,
    ImageError,
    MetricsError,
    ModelError,
    PairsError,
    RecordsError,
    RelposeError,
    RelposeFileNotFoundError,
    SynthError,
)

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
