"""Logging sinks for a run: MCAP (Foxglove, file and live; Rerun's importer) and Rerun's own .rrd."""

from .foxglove_layout import LAYOUT_FILENAME
from .mcap_recorder import MCAP_FILENAME, LiveServer, McapRecorder
from .rerun_recorder import RRD_FILENAME, RerunRecorder

__all__ = ["McapRecorder", "RerunRecorder", "LiveServer", "MCAP_FILENAME", "RRD_FILENAME", "LAYOUT_FILENAME"]
