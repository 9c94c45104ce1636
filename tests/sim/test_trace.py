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
