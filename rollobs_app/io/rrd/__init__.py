"""Rerun recordings of a run (.rrd): the writer (a sink), the blueprint, the reader.

This is the only package of rollobs that imports rerun (rerun-sdk 0.41, on first use:
``sdk``). The recording is self-describing: the scenario TOML text, the timed
parameter changes, the seed and the versions are recording properties, so a file
re-simulates to the same numbers (``resimulate``) and reads back into the Trajectory a
live run produces (``read``).

- ``layout``: the file layout (recording schema ``SCHEMA_VERSION``: the timeline, the
  entities, ``scalars()`` and ``profiles()`` of a run with a plant or on a log, the
  properties) and the ``blueprint``;
- ``writer``: ``RrdWriter`` and its checks of free space;
- ``reader``: ``read``, ``load_recording``, ``info``, ``recordings``, ``resimulate``.

Callers import from here (``from rollobs_app.io.rrd import read``); the modules of the
package import each other directly, never this face.
"""

from ...errors import RecordingError
from .layout import APPLICATION_ID, SCHEMA_VERSION, TIMELINE, blueprint, profiles, scalars
from .reader import RecordingInfo, RecordingTruncated, info, load_recording, read, recordings, resimulate
from .writer import MIN_FREE, RrdWriter

__all__ = [
    "APPLICATION_ID",
    "MIN_FREE",
    "SCHEMA_VERSION",
    "TIMELINE",
    "RecordingError",
    "RecordingInfo",
    "RecordingTruncated",
    "RrdWriter",
    "blueprint",
    "info",
    "load_recording",
    "profiles",
    "read",
    "recordings",
    "resimulate",
    "scalars",
]
