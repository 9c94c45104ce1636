"""Logging sinks for a run: the step record they read, MCAP (Foxglove, file and live; Rerun's
importer), Rerun's own .rrd, and the reader behind `mjspace inspect`."""

from .foxglove_layout import LAYOUT_FILENAME
from .mcap_recorder import MCAP_FILENAME, LiveServer, McapRecorder
from .record import Recorder, RunContext, StepRecord
from .rerun_recorder import RRD_FILENAME, RerunRecorder

__all__ = [
    "Recorder",
    "RunContext",
    "StepRecord",
    "McapRecorder",
    "RerunRecorder",
    "LiveServer",
    "MCAP_FILENAME",
    "RRD_FILENAME",
    "LAYOUT_FILENAME",
]
