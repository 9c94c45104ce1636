"""The target's trail in Rerun, in segments, so that a long run's log grows linearly.

A 3D view shows each entity's latest value at the time cursor. Re-logging the whole trail
once per batch would make the log (and the viewer's store) grow with the square of the run
length: an hour at 100 Hz would log about 7.8 GB of trail points. Instead the trail is cut
into segments of at most ``segment_points`` points, each its own entity
(``<entity>/<k>``, k = 0, 1, ...). A batch re-logs only the segments it added points to;
a full segment is never logged again. At any cursor time the view shows every segment
logged up to then, each at its latest length: the whole trail so far, as before. Each
segment starts with the last point of the one before, so the line has no gaps.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["SegmentedTrail", "TRAIL_SEGMENT_POINTS"]

TRAIL_SEGMENT_POINTS = 1000  # 10 s at 100 Hz: <= 12 KB per batch, 360 segments per hour


class SegmentedTrail:
    """Points of a polyline, handed out per segment as they change.

    entity: parent entity path of the segments; segment_points: points per segment (>= 2).
    """

    def __init__(self, entity: str, segment_points: int = TRAIL_SEGMENT_POINTS):
        if segment_points < 2:
            raise ValueError(f"segment_points must be >= 2, got {segment_points}")
        self.entity = entity
        self.segment_points = int(segment_points)
        self._buf = np.zeros((self.segment_points, 3))
        self._n = 0
        self._k = 0  # index of the segment being filled
        self._full: list[tuple[str, np.ndarray]] = []  # segments filled since the last changed()
        self._dirty = False
        self._rows: list[tuple[str, np.ndarray, int, float]] = []  # snapshots: (entity, points, step, time)

    def segment_entity(self, k: int) -> str:
        return f"{self.entity}/{k:04d}"

    def add(self, p: np.ndarray) -> None:
        """Append one point [m]."""
        if self._n == self.segment_points:  # full: hand out its last state, start the next at its end
            if self._dirty:
                self._full.append((self.segment_entity(self._k), self._buf.copy()))
            last = self._buf[-1].copy()
            self._k += 1
            self._buf[0] = last
            self._n = 1
        self._buf[self._n] = p
        self._n += 1
        self._dirty = True

    def changed(self) -> list[tuple[str, np.ndarray]]:
        """(entity, points) of every segment that gained points since the last call (copies)."""
        out = self._full
        self._full = []
        if self._dirty and self._n >= 2:  # a one-point segment draws nothing
            out.append((self.segment_entity(self._k), self._buf[: self._n].copy()))
            self._dirty = False
        return out

    def snapshot(self, step: int, t: float) -> None:
        """Keep the changed segments' state at control step `step`, time `t` [s] for send()."""
        self._rows += [(e, p, int(step), float(t)) for e, p in self.changed()]

    def send(self, rec: Any, color: list[int]) -> None:
        """The snapshots since the last send: one send_columns per segment, a row per snapshot."""
        import rerun as rr

        by_entity: dict[str, list[tuple[np.ndarray, int, float]]] = {}
        for e, p, step, t in self._rows:
            by_entity.setdefault(e, []).append((p, step, t))
        self._rows = []
        for entity, rows in by_entity.items():
            k = len(rows)
            ns = np.round(np.array([t for _p, _s, t in rows]) * 1e9).astype(np.int64)
            rec.send_columns(
                entity,
                indexes=[
                    rr.TimeColumn("step", sequence=np.array([s for _p, s, _t in rows], dtype=np.int64)),
                    rr.TimeColumn("sim_time", duration=ns.astype("timedelta64[ns]")),
                ],
                columns=rr.LineStrips3D.columns(
                    strips=[p for p, _s, _t in rows],
                    radii=[0.006] * k,
                    colors=[color] * k,
                    labels=["actual target path"] * k,
                    show_labels=[False] * k,
                ),
            )
