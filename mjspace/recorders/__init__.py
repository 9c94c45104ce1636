"""Logging sinks for a run: MCAP (Foxglove, Rerun's importer) and Rerun's own .rrd."""

from .mcap_recorder import MCAP_FILENAME, McapRecorder
from .rerun_recorder import RRD_FILENAME, RerunRecorder

__all__ = ["McapRecorder", "RerunRecorder", "MCAP_FILENAME", "RRD_FILENAME"]
