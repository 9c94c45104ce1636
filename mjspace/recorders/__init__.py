"""Logging sinks for a run: the step record they read, MCAP (Foxglove, Rerun's importer), Rerun's own
.rrd, and the reader behind `mjspace inspect`."""

from . import run_folder
from .mcap_recorder import McapRecorder
from .record import Recorder, RunContext, StepRecord
from .rerun_recorder import RerunRecorder

__all__ = ["Recorder", "RunContext", "StepRecord", "McapRecorder", "RerunRecorder", "run_folder"]
