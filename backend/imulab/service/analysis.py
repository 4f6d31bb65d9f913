"""What the dashboard computes, by concept; this module re-exports them for the API routes.

- :mod:`imulab.service.allan`: ADEV per sensor and axis, the noise fit, its table;
- :mod:`imulab.service.runs`: filter runs (filter, attitude raw and filtered, errors, verdict);
- :mod:`imulab.service.preview`: the window preview and its tuning cache;
- :mod:`imulab.service.window`: the visible range of raw / filtered / attitude channels;
- :mod:`imulab.service.tracks`: orientation tracks for the 3D view;
- :mod:`imulab.service.export`: the CSV export of a run.
"""

from __future__ import annotations

from imulab.service.allan import allan_summary
from imulab.service.channels import ATTITUDE_CHANNELS, SENSOR_CHANNELS
from imulab.service.export import comment_text, export_log
from imulab.service.preview import SETTLE, TuningCache, preview
from imulab.service.runs import BEST, PRESETS, run_filter
from imulab.service.tracks import attitude_tracks
from imulab.service.window import window

__all__ = [
    "ATTITUDE_CHANNELS",
    "BEST",
    "PRESETS",
    "SENSOR_CHANNELS",
    "SETTLE",
    "TuningCache",
    "allan_summary",
    "attitude_tracks",
    "comment_text",
    "export_log",
    "preview",
    "run_filter",
    "window",
]
