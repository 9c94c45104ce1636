"""Studies at scale: a sweep file's points on a process pool or a Ray cluster, into one Parquet table.

spec.py       the sweep file: base scenario, axes, grid / zip, repeats -> validated points
point.py      one point on a worker: its key, its run folder, its table row, the verdict
executors.py  where points run: a local process pool, Ray, or this process
driver.py     hand points out, write rows as they come, resume, stop cleanly
table.py      the Parquet table (atomic parts, consolidated)
report.py     `mjspace sweep report`: markdown and figures from the table
throughput.py runs per minute on 1 and 2 workers, pool and Ray (`mjspace bench --throughput`)
"""

from .driver import SweepRun, run_points, run_sweep, tasks_for
from .executors import InlineExecutor, LocalPool, RayExecutor
from .point import PointTask, code_version, run_point, verdict_of
from .spec import SweepPoint, SweepSpec, load_sweep, sweep_from_dict
from .table import ResultsTable, read_table

__all__ = [
    "SweepSpec",
    "SweepPoint",
    "load_sweep",
    "sweep_from_dict",
    "PointTask",
    "run_point",
    "code_version",
    "verdict_of",
    "LocalPool",
    "RayExecutor",
    "InlineExecutor",
    "SweepRun",
    "run_points",
    "run_sweep",
    "tasks_for",
    "ResultsTable",
    "read_table",
]
