"""Logging sinks for a run: the step record they read, MCAP (Foxglove, file and live; Rerun's
importer), Rerun's own .rrd, and the reader behind `mjspace inspect`."""

from . import run_folder
from .mcap_recorder import LiveServer, McapRecorder
from .record import Recorder, RunContext, StepRecord
from .rerun_recorder import RerunRecorder

__all__ = ["Recorder", "RunContext", "StepRecord", "McapRecorder", "RerunRecorder", "LiveServer", "run_folder"]
