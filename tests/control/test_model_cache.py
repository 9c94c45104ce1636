"""MuJoCo models compiled once a process (mjspace.control.model_cache): each copy is the model a
fresh compile gives, bit for bit, and its own; an edited file, include or edit compiles again; the
plant's model check is skipped only for a model and robot that passed it."""

from __future__ import annotations

import concurrent.futures
import time

import mujoco
import numpy as np
import pytest

from mjspace.control import clearance, model_cache
from mjspace.errors import ModelError
from mjspace.model.kinematics import ChainModel
from mjspace.robot.description import paper_robot
from mjspace.sim import modelcheck
from mjspace.sim.mjcf import PlantSettings, write_mjcf
from mjspace.sim.plant import DEFAULT_MODEL, Plant


def _arrays(m: mujoco.MjModel) -> dict[str, np.ndarray]:
    """Every array of the model and of its options."""
    out = {}
    for owner, prefix in ((m, ""), (m.opt, "opt.")):
        for name in dir(owner):
            if not name.startswith("_"):
                v = getattr(owner, name)
                if isinstance(v, np.ndarray | int | float):
                    out[prefix + name] = np.asarray(v)
    return out


def _same(a: mujoco.MjModel, b: mujoco.MjModel) -> list[str]:
    x, y = _arrays(a), _arrays(b)
    assert x.keys() == y.keys() and len(x) > 300
    return [k for k in x if not np.array_equal(x[k], y[k], equal_nan=True)]


def test_each_copy_is_the_fresh_compile_bit_for_bit_and_its_own():
    model_cache.clear()
    key = model_cache.key(DEFAULT_MODEL, "test")
    first = model_cache.compiled(key, lambda: mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL)))
    first.opt.timestep = 0.1  # the plant changes its copy like this
    first.actuator_gainprm[:, 0] *= 2.0
    second = model_cache.compiled(key, lambda: pytest.fail("compiled again"))
    assert _same(second, mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL))) == []
    assert second.opt.timestep == 0.0005 and not np.array_equal(first.actuator_gainprm, second.actuator_gainprm)


def test_an_edited_include_or_other_edits_compile_again(tmp_path):
    write_mjcf(tmp_path, PlantSettings(), paper_robot())
    scene = tmp_path / "scene.xml"
    build = lambda: mujoco.MjModel.from_xml_path(str(scene))  # noqa: E731
    before = model_cache.compiled(model_cache.key(scene, None), build)
    robot_file = tmp_path / "space_robot.xml"  # included by the scene
    text = robot_file.read_text()
    assert 'mass="100' in text
    robot_file.write_text(text.replace('mass="100', 'mass="101', 1))
    assert model_cache.key(scene, None) != model_cache.key(scene, "other")
    after = model_cache.compiled(model_cache.key(scene, None), build)
    assert before.body_mass.sum() + 1.0 == pytest.approx(after.body_mass.sum(), rel=1e-14)


def test_plant_and_geometry_compile_once_for_equal_inputs_and_again_for_another_target(monkeypatch):
    model_cache.clear()
    calls = []
    real = mujoco.MjSpec.compile
    monkeypatch.setattr(mujoco.MjSpec, "compile", lambda spec: calls.append(1) or real(spec))
    robot = paper_robot()
    heavy = robot.with_target(mass=150.0)
    for r in (robot, robot, heavy, heavy):
        Plant(r, DEFAULT_MODEL, set_target=r is heavy)
        clearance.Clearance(ChainModel(r), DEFAULT_MODEL)  # its shapes: the robot's, not the target's mass
    assert len(calls) == 2  # the heavy plant's model and the geometry model (the default plant: from_xml_path)
    masses = [Plant(r, DEFAULT_MODEL, set_target=r is heavy).model.body_mass.sum() for r in (heavy, robot)]
    assert masses[0] - masses[1] == pytest.approx(50.0, rel=1e-12)  # 150 kg against the file's 100 kg


def test_the_model_check_is_skipped_only_for_what_passed(monkeypatch):
    calls = []
    real = modelcheck.compare_plant
    monkeypatch.setattr(modelcheck, "compare_plant", lambda *a, **k: calls.append(1) or real(*a, **k))
    monkeypatch.setattr(modelcheck, "_PASSED", set())
    robot = paper_robot()
    plant = Plant(robot, DEFAULT_MODEL)
    modelcheck.check_plant(plant)
    modelcheck.check_plant(Plant(robot, DEFAULT_MODEL))
    assert len(calls) == 1
    heavy = robot.with_target(mass=150.0)  # the file's target is 100 kg: a mismatch, each time checked
    for _ in range(2):
        with pytest.raises(ModelError, match="mass"):
            modelcheck.check_plant(plant, heavy)
    assert len(calls) == 3


def test_threads_asking_at_once_share_one_compile():
    """Four threads ask for one key while its build is under way (the build sleeps, so each thread
    could start its own): one build, four copies of it."""
    model_cache.clear()
    key, builds = model_cache.key(DEFAULT_MODEL, "threads"), []

    def build() -> mujoco.MjModel:
        builds.append(1)
        time.sleep(0.05)
        return mujoco.MjModel.from_xml_path(str(DEFAULT_MODEL))

    with concurrent.futures.ThreadPoolExecutor(4) as pool:
        models = list(pool.map(lambda _: model_cache.compiled(key, build), range(4)))
    assert len(builds) == 1 and len({id(m) for m in models}) == 4


def test_every_file_the_mjcf_names_is_in_the_key(tmp_path):
    """A mesh and a cube texture's faces (fileright, ...) are read for the key: editing one changes
    it (the key reads bytes only; nothing is compiled here)."""
    for name in ("part.stl", "right.png", "up.png"):
        (tmp_path / name).write_bytes(b"one")
    mjcf = tmp_path / "m.xml"
    mjcf.write_text(
        '<mujoco><asset><mesh file="part.stl"/><texture type="skybox" fileright="right.png" fileup="up.png"/>'
        "</asset></mujoco>"
    )
    before = model_cache.key(mjcf, None)
    for name in ("part.stl", "right.png", "up.png"):
        (tmp_path / name).write_bytes(b"two")
        after = model_cache.key(mjcf, None)
        assert after != before, name
        before = after
