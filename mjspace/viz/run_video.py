"""``mjspace render RUN_DIR``: an MP4 of a run, MuJoCo's offscreen renderer replaying the logged states.

The states are the MuJoCo qpos the run logged on ``/mjspace/state`` in ``run.mcap`` (every
control step); the model is the run's own (``summary.json`` plant.model_path, else the
packaged scene). Each video frame shows the logged state nearest its time, in real time at
``fps``. One fixed camera frames every body position over the whole run, from above, in front
of the base on the -y side (the Rerun view's direction), so base, both arms and the target stay
in view. Headless: ``MUJOCO_GL`` defaults to ``egl`` (Mesa), ``osmesa`` works too; it must be
set before MuJoCo is imported, which the ``mjspace render`` command does.
Encoding: H.264 through imageio-ffmpeg's bundled ffmpeg.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

import numpy as np

from ..errors import ConfigError
from ..recorders.run_folder import MCAP, SUMMARY, VIDEO

__all__ = ["render_run", "read_states", "camera_framing"]

CAMERA_AZIMUTH, CAMERA_ELEVATION = 145.0, -55.0  # [deg] MuJoCo's free camera: looking along az, down 55


def read_states(mcap_path: Path) -> tuple[np.ndarray, np.ndarray]:
    """(time [s] (K,), qpos (K, nq)) from the ``/mjspace/state`` messages of a run.mcap."""
    from mcap.reader import make_reader

    times, qpos = [], []
    with open(mcap_path, "rb") as f:
        for _s, _c, m in make_reader(f).iter_messages(topics=["/mjspace/state"]):
            d = json.loads(m.data)
            if "qpos" in d:  # left out where it was not finite (a fault's last step)
                times.append(d["time"])
                qpos.append(d["qpos"])
    if not times:
        raise ConfigError(
            "RUN_DIR",
            f"{mcap_path} holds no /mjspace/state messages with qpos",
            "a run written by `mjspace run` with its MCAP log (not --no-mcap)",
        )
    return np.asarray(times), np.asarray(qpos)


def camera_framing(points: np.ndarray, fovy_deg: float) -> tuple[np.ndarray, float]:
    """Look-at point and distance [m] so the bounding sphere of the points fills the view."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    radius = max(0.5 * float(np.linalg.norm(hi - lo)), 0.5)
    return 0.5 * (lo + hi), 1.1 * radius / np.sin(np.radians(fovy_deg) / 2)


def render_run(
    run_dir: str | Path,
    out: str | Path | None = None,
    fps: int = 30,
    size: tuple[int, int] = (1280, 720),
    progress: Callable[[int], None] | None = None,
) -> Path:
    """Write the run's video (default ``RUN_DIR/run.mp4``); ``progress(k)`` after each frame."""
    import imageio_ffmpeg
    import mujoco

    run_dir = Path(run_dir)
    mcap = run_dir / MCAP
    if not mcap.is_file():
        raise ConfigError(
            "RUN_DIR",
            f"{run_dir} has no run.mcap",
            "a run folder written by `mjspace run` without --no-mcap (the video replays the logged MuJoCo states)",
        )
    summary = json.loads((run_dir / SUMMARY).read_text()) if (run_dir / SUMMARY).is_file() else {}
    from ..sim.plant import DEFAULT_MODEL

    model_path = Path(summary.get("plant", {}).get("model_path") or DEFAULT_MODEL)
    if not model_path.is_file():
        model_path = Path(DEFAULT_MODEL)
    model = mujoco.MjModel.from_xml_path(str(model_path))
    t, qpos = read_states(mcap)
    if qpos.shape[1] != model.nq:
        raise ConfigError(
            "RUN_DIR",
            f"the log's qpos has {qpos.shape[1]} entries, the model {model_path} {model.nq}",
            "render with the model the run used",
        )
    w, h = size
    model.vis.global_.offwidth = max(model.vis.global_.offwidth, w)
    model.vis.global_.offheight = max(model.vis.global_.offheight, h)
    data = mujoco.MjData(model)

    # one camera for the whole run: frame every body at every logged state (subsampled)
    pts = []
    for q in qpos[:: max(1, len(qpos) // 50)]:
        data.qpos[:] = q
        mujoco.mj_kinematics(model, data)
        pts.append(data.xpos[1:].copy())
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    look, dist = camera_framing(np.concatenate(pts), float(model.vis.global_.fovy))
    cam.lookat[:], cam.distance = look, dist
    cam.azimuth, cam.elevation = CAMERA_AZIMUTH, CAMERA_ELEVATION

    frame_times = np.arange(0.0, t[-1] + 1e-9, 1.0 / fps)
    idx = np.clip(np.searchsorted(t, frame_times, side="left"), 0, len(t) - 1)
    prev = np.clip(idx - 1, 0, len(t) - 1)
    idx = np.where(np.abs(t[prev] - frame_times) < np.abs(t[idx] - frame_times), prev, idx)  # nearest state
    out = run_dir / VIDEO if out is None else Path(out)
    writer = imageio_ffmpeg.write_frames(
        str(out), (w, h), fps=fps, codec="libx264", pix_fmt_out="yuv420p", macro_block_size=8, quality=7
    )
    writer.send(None)
    with mujoco.Renderer(model, height=h, width=w) as renderer:
        try:
            for k, i in enumerate(idx):
                data.qpos[:] = qpos[i]
                mujoco.mj_forward(model, data)
                renderer.update_scene(data, camera=cam)
                writer.send(np.ascontiguousarray(renderer.render()))
                if progress is not None:
                    progress(k)
        finally:
            writer.close()
    return out
