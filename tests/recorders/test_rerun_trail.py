"""The Rerun target trail in segments: read back from the .rrd, the latest state of every
segment joins into the whole path, and what each batch logs stays bounded (no O(n^2))."""

from __future__ import annotations

import numpy as np
import pytest
from _records import make_context, make_records
from rerun.chunk import RrdReader

from mjspace.recorders import RerunRecorder
from mjspace.recorders.inspect import format_report, inspect_report
from mjspace.recorders.rerun_recorder import ACTUAL_PATH
from mjspace.recorders.rerun_trail import SegmentedTrail

N, BATCH, SEGMENT, EVERY = 90, 10, 16, 4


@pytest.fixture(scope="module")
def records():
    return make_records(N)


def _strips(path) -> dict[str, list[tuple[int, np.ndarray]]]:
    """{segment entity: [(step, points)]} of every LineStrips3D row under the trail."""
    out: dict[str, list[tuple[int, np.ndarray]]] = {}
    for c in RrdReader(path).stream().collect().stream():
        if not c.entity_path.startswith("/" + ACTUAL_PATH + "/") or c.is_static:
            continue
        rb = c.to_record_batch()
        for step, strips in zip(rb.column("step").to_pylist(), rb.column("LineStrips3D:strips").to_pylist()):
            (strip,) = strips
            out.setdefault(c.entity_path, []).append((step, np.array(strip)))
    return out


def test_segments_join_into_the_whole_path_and_stay_bounded(tmp_path, records):
    r = RerunRecorder(batch_steps=BATCH, trail_points=SEGMENT, trail_every=EVERY)
    r.open(make_context(tmp_path))
    try:
        for rec in records:
            r.record(rec)
    finally:
        r.close(None)
    strips = _strips(tmp_path / "run.rrd")
    names = sorted(strips)
    # each segment starts at the previous one's end: SEGMENT - 1 new points per segment
    assert len(names) == int(np.ceil((N - 1) / (SEGMENT - 1)))
    last = [max(strips[n], key=lambda sp: sp[0])[1] for n in names]
    joined = np.concatenate([last[0]] + [seg[1:] for seg in last[1:]])
    want = np.array([rec.target_pos for rec in records])
    np.testing.assert_allclose(joined, want, atol=1e-6)  # float32 in Rerun
    for a, b in zip(last, last[1:]):
        np.testing.assert_array_equal(a[-1], b[0])  # no gap between segments
    # bounded: no logged strip holds more than one segment, and a full segment is not re-logged
    assert max(len(p) for rows in strips.values() for _s, p in rows) <= SEGMENT
    for n in names[:-1]:
        assert sum(len(p) == SEGMENT for _s, p in strips[n]) == 1
    # the path is brought up to date every EVERY steps and at each batch's end; what a view shows
    # at such a step (each segment's latest row up to then) is the path up to that step
    steps = {s for rows in strips.values() for s, _p in rows}
    want_steps = {k for k in range(N) if (k + 1) % EVERY == 0} | {min(k + BATCH, N) - 1 for k in range(0, N, BATCH)}
    assert steps == want_steps
    for s in sorted(steps):
        shown = [max((r for r in strips[n] if r[0] <= s), key=lambda r: r[0])[1] for n in names
                 if any(r[0] <= s for r in strips[n])]
        path = np.concatenate([shown[0]] + [seg[1:] for seg in shown[1:]])
        np.testing.assert_allclose(path, want[: s + 1], atol=1e-6)
    # mjspace inspect lists the segments as one row (every one in --json)
    rep = inspect_report(tmp_path / "run.rrd")
    assert sum(e["path"].startswith("/" + ACTUAL_PATH + "/") for e in rep["rrd"]["entities"]) == len(names)
    (row,) = [line for line in format_report(rep).splitlines() if ACTUAL_PATH in line]
    n_rows = sum(len(rows) for rows in strips.values())
    assert f"/{ACTUAL_PATH}/<0000..{len(names) - 1:04d}>" in row and row.split()[1] == str(n_rows)


def test_trail_at_each_cursor_time_is_the_path_so_far(records):
    """What a 3D view shows at a batch's time (the latest strip of each segment logged by then)
    is the path up to that step."""
    t = SegmentedTrail("trail", segment_points=5)
    pts = np.array([rec.target_pos for rec in records[:23]])
    shown: dict[str, np.ndarray] = {}
    for k, p in enumerate(pts):
        t.add(p)
        if k % 4 == 3 or k == len(pts) - 1:
            shown.update(t.changed())
            segs = [shown[n] for n in sorted(shown)]
            np.testing.assert_array_equal(np.concatenate([segs[0]] + [s[1:] for s in segs[1:]]), pts[: k + 1])
    with pytest.raises(ValueError):
        SegmentedTrail("trail", segment_points=1)
