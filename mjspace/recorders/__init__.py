"""Logging sinks for a run: the step record they read, MCAP (Foxglove, Rerun's importer), Rerun's own
.rrd, and the reader behind `mjspace inspect`."""

from .mcap_recorder import MCAP_FILENAME, McapRecorder
from .record import Recorder, RunContext, StepRecord
from .rerun_recorder import RRD_FILENAME, RerunRecorder

__all__ = ["Recorder", "RunContext", "StepRecord", "McapRecorder", "RerunRecorder", "MCAP_FILENAME", "RRD_FILENAME"]
