"""The per-step trace: every row kept, in bounded memory (full chunks spooled to disk)."""

from __future__ import annotations

import numpy as np
import pytest

from mjspace.sim.trace import Trace


def _rows(n):
    rng = np.random.default_rng(0)
    return [
        dict(
            time=0.01 * i,
            v=rng.normal(size=3),
            status=("solved", "relaxed", "end")[i % 3],
            flag=bool(i % 2),
            iterations=i,
        )
        for i in range(n)
    ]


def test_spooled_columns_equal_what_was_added(tmp_path):
    rows = _rows(23)
    tr = Trace(chunk=5)  # 4 full chunks on disk, 3 rows in memory
    for r in rows:
        tr.add(**r)
    assert len(tr) == 23 and len(tr._buf["v"]) == 5  # memory holds one chunk per column
    assert np.array_equal(tr.array("v"), np.array([r["v"] for r in rows]))
    assert tr.rows["status"].tolist() == [r["status"] for r in rows]
    assert tr.array("flag").dtype == bool and tr.array("iterations").dtype.kind == "i"
    assert tr.rows.get("missing", []) == [] and set(tr.rows) == set(rows[0])
    tr.save(tmp_path / "t.npz")
    z = np.load(tmp_path / "t.npz")
    assert sorted(z.files) == sorted(rows[0])
    assert np.array_equal(z["time"], [r["time"] for r in rows]) and z["status"].dtype.kind == "U"


def test_rows_must_keep_their_keys():
    tr = Trace()
    tr.add(a=1.0, b=2.0)
    with pytest.raises(KeyError):
        tr.add(a=1.0)


def test_spool_is_removed_with_the_trace():
    tr = Trace(chunk=2)
    for r in _rows(5):
        tr.add(**r)
    spool = tr._spool
    assert spool.is_dir()
    del tr
    assert not spool.exists()


def test_saved_members_are_what_np_save_writes(tmp_path):
    """timeseries.npz is streamed from the spool; each member must still be byte for byte the
    .npy that numpy writes for the whole column (so any reader of .npz files reads it)."""
    import io
    import zipfile

    rows = _rows(23)
    tr = Trace(chunk=5)
    for r in rows:
        tr.add(**r)
    tr.save(tmp_path / "t.npz", mjcf_xml="<mujoco/>")
    with zipfile.ZipFile(tmp_path / "t.npz") as zf:
        for k in [*tr.columns(), "mjcf_xml"]:
            want = io.BytesIO()
            np.lib.format.write_array(want, np.asarray("<mujoco/>") if k == "mjcf_xml" else tr.array(k),
                                      allow_pickle=False)
            assert zf.read(f"{k}.npy") == want.getvalue(), k
    empty = Trace()
    empty.add(**rows[0])  # one row, nothing spooled
    empty.save(tmp_path / "e.npz")
    assert np.load(tmp_path / "e.npz")["v"].shape == (1, 3)


def test_summary_joint_rates_in_blocks_equal_the_whole_array_figures(monkeypatch):
    """The summary reduces commands and rates in row blocks (memory); the figures must be those of
    the whole arrays, NaN included (a faulted run's last rates)."""
    from mjspace.control.pieces.rate_limit import beyond_limit
    from mjspace.sim import summary, trace

    rng = np.random.default_rng(3)
    n, rows, limit = 4, 23, 0.5
    cmd, act = rng.normal(0, 0.4, (rows, n)), rng.normal(0, 0.4, (rows, n))
    active = rng.random(rows) > 0.3
    tr = Trace(chunk=5)
    for i in range(rows):
        tr.add(command=cmd[i], thetadot=act[i], active=active[i])
    want = {
        "limit": limit,
        "max_commanded": float(np.abs(cmd[active]).max()),
        "max_actual": float(np.abs(act).max()),
        "commanded_limit_violations": int(beyond_limit(cmd[active], limit).any(axis=1).sum()),
        "actual_limit_violations": int((np.abs(act) > limit * (1 + summary.ACTUAL_MARGIN)).any(axis=1).sum()),
    }
    for block in (4, 7, 1000):
        monkeypatch.setattr(trace, "BLOCK_ROWS", block)
        assert summary._joint_rates(tr.rows, tr.array("active"), n, limit) == want
    assert want["commanded_limit_violations"] > 0 and want["actual_limit_violations"] > 0
    tr.add(command=cmd[0], thetadot=np.full(n, np.nan), active=True)
    monkeypatch.setattr(trace, "BLOCK_ROWS", 4)
    assert summary._joint_rates(tr.rows, tr.array("active"), n, limit)["max_actual"] is None  # NaN, as before


def test_summary_status_counts_in_blocks(monkeypatch):
    from mjspace.sim import summary, trace

    tr = Trace(chunk=5)
    names = [("solved", "relaxed", "solved", "pinv")[i % 4] for i in range(23)]
    for s in names:
        tr.add(status=s, relaxed=s == "relaxed", active=True, equality_miss=0.0, sigma_min=1.0, damping=0.0, solves=1,
               capped=0, failed=0, iterations=3,
               min_max_rate=float("nan"))
    monkeypatch.setattr(trace, "BLOCK_ROWS", 6)
    got = summary._solver(tr.rows, tr.array("active"), 0.5)["status_counts"]
    assert got == {s: names.count(s) for s in sorted(set(names))} and list(got) == sorted(set(names))


def test_read_returns_any_row_range_across_spool_and_chunk():
    """Trace.read (the end of a run's block reader) gives rows [start, stop) wherever they live:
    on disk, in the current chunk, or both."""
    rows = _rows(23)
    tr = Trace(chunk=5)  # rows 0..19 spooled, 20..22 in memory
    for r in rows:
        tr.add(**r)
    whole = tr.array("v")
    for start, stop in ((0, 23), (0, 5), (3, 17), (18, 22), (20, 23), (21, 40), (22, 22)):
        assert np.array_equal(tr.read("v", start, stop), whole[start:stop]), (start, stop)
    assert tr.read("status", 19, 21).tolist() == [rows[19]["status"], rows[20]["status"]]  # disk, chunk
