"""The .rrd in Rerun's real viewer, headless on software Vulkan (Mesa's lavapipe).

The viewer binary of the installed rerun-sdk is spawned headless; the recorder first streams a
run into it live (``RerunRecorder(connect=...)``, what ``mjspace run --connect`` does), then the
written .rrd is opened, the time set, and the viewer's own state and a screenshot of the 3D view
are checked: every view is free of reports, each text view shows one document, the 3D view is
not empty. Skipped where no Vulkan driver is installed (``.ci/run`` installs Debian's
``mesa-vulkan-drivers``).
"""

from __future__ import annotations

import glob
import io
import os
import socket
import sys
import time
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _records import make_context, make_records  # noqa: E402

from mjspace.recorders import RerunRecorder  # noqa: E402

_ICDS = glob.glob("/usr/share/vulkan/icd.d/*.json") + glob.glob("/etc/vulkan/icd.d/*.json")
pytestmark = [
    pytest.mark.slow,
    pytest.mark.skipif(not _ICDS, reason="no Vulkan driver (Debian: apt-get install mesa-vulkan-drivers); "
                                         "Rerun's headless viewer renders with Vulkan only"),
]
N_STEPS = 120
SHOT_TIME = 1.0  # [s] the time the screenshot is taken at


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(pred, timeout: float, what: str):
    t_end = time.monotonic() + timeout
    while time.monotonic() < t_end:
        try:
            out = pred()
        except Exception:  # the viewer is not up yet
            out = None
        if out:
            return out
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture(scope="module")
def viewer():
    import rerun_cli
    from rerun.experimental import ViewerClient

    exe = os.path.join(os.path.dirname(rerun_cli.__file__), "rerun")
    port = _free_port()
    v = ViewerClient.spawn(headless=True, port=port, executable_path=exe, hide_welcome_screen=True)
    try:
        _wait(v.get_state, 30, "the headless viewer to answer")
        yield v, port
    finally:
        v.quit()


def test_live_stream_then_file_in_the_real_viewer(viewer, tmp_path):
    from rerun.chunk import RrdReader

    viewer, port = viewer
    # --connect: stream while recording, the file written alongside
    rec = RerunRecorder(batch_steps=40, connect=f"127.0.0.1:{port}")
    rec.open(make_context(tmp_path, run_name="viewer-test"))
    try:
        for r in make_records(N_STEPS):
            rec.record(r)
    finally:
        rec.close({"ended": "completed"})
    state = _wait(lambda: (s := viewer.get_state()) and any(
        r.store_id.endswith(":viewer-test") and len(r.timelines) == 2 for r in s.recordings) and s, 30,
        "the live stream to arrive")
    live = [r for r in state.recordings if r.store_id.endswith(":viewer-test")][0]
    assert {t.name for t in live.timelines} == {"sim_time", "step"}
    assert max(t.end for t in live.timelines if t.name == "step") == N_STEPS - 1
    viewer.close("all")

    viewer.open(str(tmp_path / "run.rrd"))
    _wait(lambda: (s := viewer.get_state()) and not s.loading and s.recordings and s.views, 60, "the file to load")
    time.sleep(2.0)  # chunks still stream in after loading ends
    viewer.set_time("sim_time", duration=SHOT_TIME, play_state="paused")
    time.sleep(2.0)
    state = viewer.get_state()

    # no view in error
    assert state.views, "no views: the blueprint did not load"
    for v in state.views:
        assert v.reports == [], (v.name, v.reports)
    # one text document per text view (the viewer shows an error for more, not listed in reports)
    store = RrdReader(tmp_path / "run.rrd").stream().collect()
    docs = {c.entity_path for c in store.stream() if any(n.startswith("TextDocument:") for n in c.to_record_batch().schema.names)}
    text_views = [v for v in state.views if v.view_class == "TextDocument"]
    assert len(text_views) == 3
    for v in text_views:
        under = [d for d in docs if d == v.origin or d.startswith(v.origin.rstrip("/") + "/")]
        assert len(under) == 1, (v.origin, under)
    # the 3D view is not empty: the robot's geoms are bright against the dark background and grid
    (view3d,) = [v for v in state.views if v.view_class == "3D"]
    png = viewer.take_screenshot(view3d.view_id)
    from matplotlib.image import imread

    img = imread(io.BytesIO(png), format="png")[..., :3]
    (tmp_path / "view3d.png").write_bytes(png)
    lit = float(np.mean(img.max(axis=2) > 0.4))
    # measured: about 9 % of the pixels (base, arms, target, ellipsoid); the empty background and its
    # grid lines stay below 0.3 in every channel
    assert lit > 0.02, f"3D view looks empty: {lit:.4f} of its pixels are lit ({tmp_path / 'view3d.png'})"
    by_name = {v.name: v for v in state.views}
    assert {"robot", "m^s", "tracking error [m]", "joint rates left [rad/s]", "|P|"} <= set(by_name)
