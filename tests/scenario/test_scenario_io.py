"""Scenario files: the packaged paper scenarios, strict validation, TOML round-trip, overrides."""

from __future__ import annotations

import dataclasses
import math
import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mjspace.errors import ConfigError
from mjspace.scenario import schema
from mjspace.scenario import toml_io as scenario_io
from mjspace.scenario.settings import ControllerSettings, ModelSettings, PlantOverrides, Scenario, Trajectory
from mjspace.scenario.toml_io import (
    SCENARIO_DIR,
    load_scenario,
    scenario_from_dict,
    scenario_names,
    scenario_to_dict,
    scenario_to_toml,
    with_overrides,
)

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _load_text(text: str | bytes) -> Scenario:
    """Write ``text`` to a temporary .toml file and load it."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "case.toml"
        if isinstance(text, bytes):
            path.write_bytes(text)
        else:
            path.write_text(text, encoding="utf-8")
        return load_scenario(path)


# --------------------------------------------------------------------------------------
# the packaged scenarios
# --------------------------------------------------------------------------------------


def test_scenario_names_and_dir():
    assert SCENARIO_DIR.is_dir()
    assert SCENARIO_DIR == Path(scenario_io.__file__).resolve().parent / "packaged"
    assert scenario_names() == [
        "circle",
        "circle_base_attitude",
        "circle_clearance",
        "circle_drifting_obstacle",
        "circle_obstacles",
        "heavy_target_circle",
        "self_motion",
        "self_motion_limits",
        "sine",
        "single_arm_transport",
        "three_arm_circle",
        "transport",
    ]


def test_self_motion_values():
    s = load_scenario("self_motion")
    assert s.name == "self_motion"
    assert s.trajectory.kind == "hold"
    assert s.trajectory.position == (2.5, 0.0, 0.0)
    assert s.trajectory.duration == 10.0
    assert s.controller.method == "qp"
    assert s.controller.index == "mw"
    assert s.controller.normalize_gradient is True
    assert s.controller.alpha == 30.0  # chosen by measured convergence (self_motion.toml)


def test_circle_values():
    s = load_scenario("circle")
    t = s.trajectory
    assert s.name == "circle"
    assert (t.kind, t.center, t.radius, t.period, t.duration) == ("circle", (1.7, 0.0, 0.0), 0.3, 10.0, 10.0)
    # r_t = [1.7 + 0.3 cos(pi t/5), 0.3 sin(pi t/5), 0]: angular rate 2 pi / period = pi / 5
    assert math.isclose(2 * math.pi / t.period, math.pi / 5)
    c = s.controller
    assert (c.method, c.index, c.alpha) == ("qp", "ms", 35.0)


def test_sine_values():
    s = load_scenario("sine")
    t = s.trajectory
    assert s.name == "sine"
    assert (t.kind, t.start, t.amplitude, t.period, t.duration) == ("sine", (1.5, 0.0, 0.0), 0.5, 12.0, 12.0)
    # r_t = [1.5 + t/12, 0.5 sin(pi t/6), 0]
    assert t.speed == 0.08333333333333333 == 1.0 / 12.0
    assert math.isclose(2 * math.pi / t.period, math.pi / 6)
    c = s.controller
    assert (c.method, c.index, c.alpha) == ("qp", "ms", 45.0)


@pytest.mark.parametrize("name", ["circle", "self_motion", "sine"])
def test_packaged_files_have_header_and_load_by_path(name):
    path = SCENARIO_DIR / f"{name}.toml"
    text = path.read_text(encoding="utf-8")
    assert text.startswith("#")
    assert "mjspace/scenario/settings.py" in text  # "unlisted fields take the defaults in ..."
    assert (SCENARIO_DIR.parents[1] / "scenario" / "settings.py").is_file()  # the file the header names
    assert load_scenario(path) == load_scenario(name) == load_scenario(str(path))


@pytest.mark.parametrize("name", ["circle", "self_motion", "sine"])
def test_packaged_round_trip(name):
    s = load_scenario(name)
    assert _load_text(scenario_to_toml(s)) == s
    assert scenario_from_dict(scenario_to_dict(s)) == s


# --------------------------------------------------------------------------------------
# schema sanity
# --------------------------------------------------------------------------------------


def test_schema_matches_dataclasses():
    """Every dataclass field has a validator and vice versa (catches a field added to one only)."""
    assert schema.schema_fields() == schema.dataclass_fields()
    assert set(schema.TOP) | set(schema.TABLES) == {f.name for f in dataclasses.fields(Scenario)}


def test_defaults_are_valid():
    assert scenario_from_dict({}) == Scenario()
    assert _load_text("") == Scenario()
    assert _load_text(scenario_to_toml(Scenario())) == Scenario()


def test_int_accepted_for_float_and_vectors_become_tuples():
    s = scenario_from_dict({"trajectory": {"duration": 3, "position": [1, 2, 3]}, "controller": {"alpha": 0}})
    assert s.trajectory.duration == 3.0 and isinstance(s.trajectory.duration, float)
    assert s.trajectory.position == (1.0, 2.0, 3.0)
    assert all(isinstance(x, float) for x in s.trajectory.position)
    assert isinstance(s.controller.alpha, float)


def test_optional_plant_fields():
    s = scenario_from_dict({"plant": {"integrator": "implicitfast", "timestep": 0.002}})
    assert s.plant.integrator == "implicitfast" and s.plant.timestep == 0.002
    assert "integrator" not in scenario_to_dict(Scenario())["plant"]
    assert "timestep" not in scenario_to_toml(Scenario())
    assert _load_text(scenario_to_toml(s)) == s


def test_control_period_must_be_multiple_of_timestep():
    ok = scenario_from_dict({"controller": {"control_period": 0.01}, "plant": {"timestep": 0.002}})
    assert ok.controller.control_period == 0.01
    for cp, ts in [(0.01, 0.003), (0.001, 0.002), (1.0, 5e-324)]:
        with pytest.raises(ConfigError) as e:
            scenario_from_dict({"controller": {"control_period": cp}, "plant": {"timestep": ts}})
        assert e.value.field == "controller.control_period"
        assert "multiple" in str(e.value)


# --------------------------------------------------------------------------------------
# bad input -> ConfigError naming the field and what is valid
# --------------------------------------------------------------------------------------

NAN = float("nan")
INF = float("inf")

# (dict, field, substrings the message must contain)
BAD = [
    ({"controller": {"rate_limit": -0.5}}, "controller.rate_limit", ["-0.5", "0 < rate_limit <= 100"]),
    ({"controller": {"rate_limit": 0}}, "controller.rate_limit", ["0 < rate_limit <= 100"]),
    ({"controller": {"rate_limit": 101}}, "controller.rate_limit", ["0 < rate_limit <= 100"]),
    ({"trajectory": {"duration": 0.0}}, "trajectory.duration", ["0 < duration <= 3600"]),
    ({"trajectory": {"duration": 3600.5}}, "trajectory.duration", ["0 < duration <= 3600"]),
    ({"trajectory": {"radius": -1e-9}}, "trajectory.radius", ["0 <= radius <= 5"]),
    ({"trajectory": {"period": 0}}, "trajectory.period", ["0.1 <= period <= 3600"]),
    ({"trajectory": {"amplitude": -1}}, "trajectory.amplitude", ["0 <= amplitude <= 5"]),
    ({"trajectory": {"speed": INF}}, "trajectory.speed", ["not a finite number", "finite"]),
    ({"controller": {"alpha": -1.0}}, "controller.alpha", ["0 <= alpha <= 10000"]),
    ({"controller": {"alpha": INF}}, "controller.alpha", ["inf", "not a finite number"]),
    ({"controller": {"alpha": NAN}}, "controller.alpha", ["nan", "not a finite number", "0 <= alpha <= 10000"]),
    ({"controller": {"alpha": 10**400}}, "controller.alpha", ["not a finite number"]),
    ({"controller": {"gp_gain": -1}}, "controller.gp_gain", ["0 <= gp_gain <= 10000"]),
    ({"controller": {"feedback_gain": 0}}, "controller.feedback_gain", ["0 < feedback_gain <= 1000"]),
    ({"controller": {"control_period": 0}}, "controller.control_period", ["0 < control_period <= 1"]),
    ({"controller": {"control_period": 1.5}}, "controller.control_period", ["0 < control_period <= 1"]),
    ({"controller": {"gradient_step": 0.1}}, "controller.gradient_step", ["0 < gradient_step <= 0.01"]),
    ({"controller": {"gradient_step": 0}}, "controller.gradient_step", ["0 < gradient_step <= 0.01"]),
    ({"controller": {"eps": 1}}, "controller.eps", ["0 < eps <= 0.01"]),
    ({"controller": {"relax_damping": 0}}, "controller.relax_damping", ["0 < relax_damping <= 1"]),
    ({"controller": {"relax_damping": 2}}, "controller.relax_damping", ["0 < relax_damping <= 1"]),
    ({"controller": {"damping_threshold": -1}}, "controller.damping_threshold", ["0 <= damping_threshold <= 1"]),
    ({"plant": {"timestep": 0}}, "plant.timestep", ["0 < timestep <= 0.1"]),
    ({"plant": {"timestep": 0.5}}, "plant.timestep", ["0 < timestep <= 0.1"]),
    ({"plant": {"weld_tear_pos": 0}}, "plant.weld_tear_pos", ["0 < weld_tear_pos <= 1"]),
    ({"plant": {"weld_tear_rot": -1}}, "plant.weld_tear_rot", ["0 < weld_tear_rot <= 3.14159"]),
    # physical ranges: every number has both bounds (a sine at 1e20 m/s once ran and passed)
    ({"trajectory": {"speed": 1e20}}, "trajectory.speed", ["-5 <= speed <= 5 [m/s]"]),
    ({"trajectory": {"radius": 50}}, "trajectory.radius", ["0 <= radius <= 5"]),
    ({"trajectory": {"start": [1.5, 0, 1e9]}}, "trajectory.start", ["element 2", "each -10 <= x <= 10"]),
    ({"controller": {"alpha": 1e9}}, "controller.alpha", ["0 <= alpha <= 10000"]),
    ({"plant": {"abort_tracking_error": 1e6}}, "plant.abort_tracking_error", ["abort_tracking_error <= 10"]),
    # unknown keys
    ({"nmae": "x"}, "nmae", ["unknown key", "name", "description", "trajectory", "plant"]),
    ({"trajectory": {"radiuss": 0.3}}, "trajectory.radiuss", ["unknown key", "did you mean 'radius'", "center"]),
    ({"controller": {"Method": "qp"}}, "controller.Method", ["unknown key", "method", "rate_limit"]),
    ({"model": {"include": True}}, "model.include", ["unknown key", "include_target"]),
    ({"plant": {"dt": 0.001}}, "plant.dt", ["unknown key", "timestep", "integrator"]),
    ({3: 1}, "3", ["keys must be strings"]),
    # wrong types
    ({"trajectory": {"duration": "10"}}, "trajectory.duration", ["expected a number", "str", "'10'"]),
    ({"trajectory": {"duration": [10.0]}}, "trajectory.duration", ["expected a number", "list"]),
    ({"controller": {"rate_limit": True}}, "controller.rate_limit", ["expected a number", "bool", "True"]),
    ({"trajectory": {"position": [1.0, True, 0.0]}}, "trajectory.position", ["element 1", "bool"]),
    ({"controller": {"normalize_gradient": 1.0}}, "controller.normalize_gradient", ["expected a boolean", "float"]),
    ({"controller": {"feasibility_lp": "yes"}}, "controller.feasibility_lp", ["expected a boolean", "true or false"]),
    ({"model": {"include_target": 1}}, "model.include_target", ["expected a boolean", "int"]),
    ({"controller": {"method": 1}}, "controller.method", ["expected a string", "'qp', 'pi', 'gp'"]),
    ({"name": 5}, "name", ["expected a string"]),
    ({"name": ""}, "name", ["must not be empty", "non-empty string"]),
    ({"name": "   "}, "name", ["must not be empty"]),
    ({"description": None}, "description", ["expected a string"]),
    ({"name": "\ud800"}, "name", ["not valid Unicode"]),
    ({"trajectory": "circle"}, "trajectory", ["expected a table", "kind"]),
    ({"plant": [1, 2]}, "plant", ["expected a table", "timestep"]),
    # enumerations
    ({"trajectory": {"kind": "line"}}, "trajectory.kind", ["'line'", "'hold', 'circle', 'sine'"]),
    ({"trajectory": {"kind": "Circle"}}, "trajectory.kind", ["did you mean 'circle'"]),
    ({"trajectory": {"frame": "world"}}, "trajectory.frame", ["'inertial', 'base'"]),
    ({"trajectory": {"pose": "orientation"}}, "trajectory.pose", ["'full', 'position'"]),
    ({"controller": {"method": "lsq"}}, "controller.method", ["unknown value 'lsq'", "'qp', 'pi', 'gp'"]),
    ({"controller": {"index": "mv"}}, "controller.index", ["'mw', 'ms'"]),
    ({"controller": {"gradient": "slow"}}, "controller.gradient", ["'fast', 'reference'"]),
    ({"controller": {"solver": "gurobi"}}, "controller.solver", ["'osqp', 'daqp'"]),
    ({"plant": {"integrator": "rk4"}}, "plant.integrator", ["did you mean 'RK4'", "case-sensitive", "'Euler'"]),
    ({"plant": {"integrator": "euler"}}, "plant.integrator", ["did you mean 'Euler'"]),
    ({"plant": {"integrator": ""}}, "plant.integrator", ["'implicitfast'"]),
    # vectors
    ({"trajectory": {"position": [1.0, 2.0]}}, "trajectory.position", ["3 numbers", "got 2"]),
    ({"trajectory": {"center": [1, 2, 3, 4]}}, "trajectory.center", ["3 numbers", "got 4"]),
    ({"trajectory": {"start": 1.5}}, "trajectory.start", ["3 numbers", "float"]),
    ({"trajectory": {"start": "1,2,3"}}, "trajectory.start", ["3 numbers", "str"]),
    ({"trajectory": {"center": [1.0, NAN, 0.0]}}, "trajectory.center", ["not a finite number"]),
    ({"trajectory": {"position": [1.0, "0", 0.0]}}, "trajectory.position", ["element 1", "str"]),
]


@pytest.mark.parametrize(("d", "field", "needles"), BAD, ids=[f"{i}-{b[1]}" for i, b in enumerate(BAD)])
def test_bad_dict_raises_config_error(d, field, needles):
    with pytest.raises(ConfigError) as e:
        scenario_from_dict(d, source="bad.toml")
    assert e.value.field == field
    msg = str(e.value)
    assert msg.startswith(f"{field}: ")
    assert "bad.toml" in msg
    assert e.value.valid  # every message says what is valid
    for needle in needles:
        assert needle in msg, (needle, msg)


@pytest.mark.parametrize("junk", [None, 3, "name = 'x'", [1, 2], 1.5])
def test_non_dict_top_level(junk):
    with pytest.raises(ConfigError) as e:
        scenario_from_dict(junk)
    assert e.value.field == "scenario"


def test_bad_toml_text_reports_line_and_column():
    with pytest.raises(ConfigError) as e:
        _load_text('name = "x"\n[trajectory]\nduration = = 3\n')
    assert e.value.field == "scenario"
    assert "case.toml" in str(e.value)
    assert "line 3" in str(e.value) and "column" in str(e.value)


def test_bad_value_in_file_names_file_and_field():
    with pytest.raises(ConfigError) as e:
        _load_text("[controller]\nrate_limit = -1.0\n")
    assert e.value.field == "controller.rate_limit"
    assert "case.toml" in str(e.value)


def test_toml_nan_rejected():
    with pytest.raises(ConfigError) as e:
        _load_text("[trajectory]\nradius = nan\n")
    assert e.value.field == "trajectory.radius" and "finite" in str(e.value)


def test_unknown_name():
    with pytest.raises(ConfigError) as e:
        load_scenario("circl")
    assert e.value.field == "scenario"
    msg = str(e.value)
    assert "'circl'" in msg and "did you mean 'circle'" in msg
    assert all(repr(n) in msg for n in scenario_names())
    assert "a path to a .toml file" in msg


def test_missing_file(tmp_path):
    with pytest.raises(ConfigError) as e:
        load_scenario(tmp_path / "nope.toml")
    assert e.value.field == "scenario" and "nope.toml" in str(e.value) and "not found" in str(e.value)
    with pytest.raises(ConfigError):
        load_scenario(str(tmp_path / "nope.toml"))


def test_directory_and_binary_file(tmp_path):
    d = tmp_path / "dir.toml"
    d.mkdir()
    with pytest.raises(ConfigError) as e:
        load_scenario(d)
    assert e.value.field == "scenario" and "dir.toml" in str(e.value)
    with pytest.raises(ConfigError) as e:
        _load_text(b"\xff\xfe name = 1")
    assert "UTF-8" in str(e.value)


def test_deeply_nested_toml():
    with pytest.raises(ConfigError) as e:
        _load_text("name = " + "[" * 5000)
    assert e.value.field == "scenario"


def test_bad_argument_type():
    with pytest.raises(ConfigError):
        load_scenario(42)  # type: ignore[arg-type]


def test_to_toml_validates():
    s = Scenario(trajectory=Trajectory(duration=math.nan))
    with pytest.raises(ConfigError) as e:
        scenario_to_toml(s)
    assert e.value.field == "trajectory.duration"


# --------------------------------------------------------------------------------------
# overrides
# --------------------------------------------------------------------------------------


def test_with_overrides():
    s = load_scenario("circle")
    s2 = with_overrides(s, **{"trajectory.duration": 2, "controller.method": "pi", "name": "short"})
    assert s2.trajectory.duration == 2.0 and s2.controller.method == "pi" and s2.name == "short"
    assert s.trajectory.duration == 10.0 and s.controller.method == "qp"  # original untouched
    assert dataclasses.replace(s2, name="circle") == with_overrides(
        s, **{"trajectory.duration": 2.0, "controller.method": "pi"}
    )
    assert with_overrides(s) == s
    s3 = with_overrides(s, **{"plant.timestep": 0.002, "plant.integrator": "RK4"})
    assert (s3.plant.timestep, s3.plant.integrator) == (0.002, "RK4")
    s4 = with_overrides(s3, **{"plant.timestep": None, "plant.integrator": None})
    assert s4 == s
    s5 = with_overrides(s, **{"trajectory.center": (0, 1, 2)})
    assert s5.trajectory.center == (0.0, 1.0, 2.0)


@pytest.mark.parametrize(
    ("kw", "field", "needle"),
    [
        ({"trajectory.durration": 2.0}, "trajectory.durration", "did you mean 'duration'"),
        ({"controler.method": "pi"}, "controler.method", "controller.method"),
        ({"trajectory": {}}, "trajectory", "trajectory.duration"),
        ({"trajectory.center.x": 1.0}, "trajectory.center.x", "trajectory.center"),
        ({"bogus": 1}, "bogus", "controller.rate_limit"),
        ({"": 1}, "", "name"),
        ({"controller.rate_limit": -1}, "controller.rate_limit", "0 < rate_limit <= 100"),
        ({"controller.method": "lsq"}, "controller.method", "'qp', 'pi', 'gp'"),
        ({"trajectory.duration": None}, "trajectory.duration", "expected a number"),
        ({"plant.integrator": "rk4"}, "plant.integrator", "did you mean 'RK4'"),
    ],
)
def test_with_overrides_errors(kw, field, needle):
    with pytest.raises(ConfigError) as e:
        with_overrides(load_scenario("circle"), **kw)
    assert e.value.field == field
    assert needle in str(e.value)


# --------------------------------------------------------------------------------------
# property tests
# --------------------------------------------------------------------------------------


def _num(spec: schema.Spec) -> st.SearchStrategy[float | int]:
    """Valid numbers for a float spec: floats in the range, and some ints."""
    floats = st.floats(
        min_value=spec.lo,
        max_value=spec.hi,
        exclude_min=spec.lo_open and spec.lo is not None,
        exclude_max=spec.hi_open and spec.hi is not None,
        allow_nan=False,
        allow_infinity=False,
    )
    # the smallest whole number inside the range (0.1 <= period: 1, not 0)
    lo = None if spec.lo is None else (math.floor(spec.lo) + 1 if spec.lo_open else math.ceil(spec.lo))
    hi = None if spec.hi is None else math.floor(spec.hi)
    if lo is not None and hi is not None and lo > hi:
        return floats
    return floats | st.integers(min_value=lo, max_value=hi)


def _value(spec: schema.Spec) -> st.SearchStrategy:
    if spec.kind == "float":
        return _num(spec)
    if spec.kind == "bool":
        return st.booleans()
    if spec.kind == "int":
        return st.integers(min_value=int(spec.lo), max_value=int(spec.hi))
    if spec.kind == "enum":
        return st.sampled_from(spec.choices)
    if spec.kind == "str":
        text = st.text(st.characters(exclude_categories=("Cs",)), max_size=30)
        return text.filter(str.strip) if spec.nonempty else text
    if spec.kind == "vec3":
        x = st.floats(spec.lo, spec.hi, allow_nan=False) | st.integers(int(spec.lo), int(spec.hi))
        return st.lists(x, min_size=3, max_size=3) | st.tuples(x, x, x)
    if spec.kind == "inertia":  # physical principal moments: c between |a - b| and a + b
        pos = st.floats(0.1, 100.0)
        principal = st.tuples(pos, pos, st.floats(0.05, 0.95)).map(
            lambda t: [t[0], t[1], abs(t[0] - t[1]) + t[2] * (t[0] + t[1] - abs(t[0] - t[1]))]
        )
        return principal | principal.map(lambda d: [[d[0], 0.0, 0.0], [0.0, d[1], 0.0], [0.0, 0.0, d[2]]])
    if spec.kind == "grasps":
        x = st.floats(-2.0, 2.0)
        quat = st.tuples(st.floats(0.1, 1.0), x, x, x).map(lambda q: [c / math.sqrt(sum(v * v for v in q)) for c in q])
        frame = st.fixed_dictionaries({"pos": st.lists(x, min_size=3, max_size=3), "quat": quat})
        return st.dictionaries(st.sampled_from(["left", "right", "arm1"]), frame, min_size=1, max_size=2)
    if spec.kind == "waypoints":  # a valid path: t from 0 up, attitudes within 90 deg of the identity
        x = st.floats(-2.0, 2.0)
        quat = st.tuples(st.floats(0.8, 1.0), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)).map(
            lambda q: [c / math.sqrt(sum(v * v for v in q)) for c in q]
        )
        point = st.fixed_dictionaries({"pos": st.lists(x, min_size=3, max_size=3), "quat": quat})
        return st.lists(point, min_size=2, max_size=4).map(lambda ps: [{"t": 0.5 * i, **p} for i, p in enumerate(ps)])
    if spec.kind == "names":
        return st.lists(st.sampled_from(["closed_chain", "manipulability", "rate_limit", "x_2"]), unique=True)
    raise AssertionError(spec.kind)


@st.composite
def _obstacle(draw, free: bool, listed: bool) -> dict:
    """A valid obstacle table: its size the count its kind takes (or 3), at rest unless floating."""
    specs = schema.TABLES["obstacle"][1]
    kinds = [k for k in specs["kind"].choices if listed is False or k != "none"]
    kind = draw(st.sampled_from(kinds))
    t: dict = {} if kind == "none" and draw(st.booleans()) else {"kind": kind}
    if draw(st.booleans()):
        t["name"] = draw(st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True))
    k = {"none": 3, "sphere": 1, "capsule": 2, "box": 3}[kind]
    if draw(st.booleans()):
        t["size"] = draw(
            st.lists(st.floats(1e-3, 5.0), min_size=k, max_size=k)
            | st.lists(st.floats(1e-3, 5.0), min_size=3, max_size=3)
        )
    for f in ("position", "mass"):
        if draw(st.booleans()):
            t[f] = draw(_value(specs[f]))
    if free and draw(st.booleans()):
        t["floating"] = True
        for f in ("velocity", "angular_velocity"):
            if draw(st.booleans()):
                t[f] = draw(_value(specs[f]))
    return t


def _distinct_names(obs: list[dict]) -> list[dict]:
    """Obstacle tables whose names (their own, else "obstacle<i>") are all different."""
    seen = set()
    for i, t in enumerate(obs):
        name = t.get("name", f"obstacle{i}")
        if name in seen or any(t.get("name") is None and f"obstacle{i}" == o.get("name") for o in obs):
            t["name"] = f"x{i}_{len(seen)}"
            name = t["name"]
        seen.add(name)
    return obs


@st.composite
def valid_dicts(draw) -> dict:
    """A random valid scenario dict; each key present or absent (then the default)."""
    d: dict = {}
    for k, spec in schema.TOP.items():
        if draw(st.booleans()):
            d[k] = draw(_value(spec))
    for tname, (_, specs) in schema.TABLES.items():
        if tname == "obstacle" or (not draw(st.booleans()) and tname != "plant"):
            continue
        t = {}
        for k, spec in specs.items():
            if k == "control_period":
                continue  # drawn below, consistent with plant.timestep
            if draw(st.booleans()):
                if k == "attitude":  # a rotation vector of length <= pi: each element within +-1.8 rad
                    t[k] = draw(st.lists(st.floats(-1.8, 1.8), min_size=3, max_size=3))
                    continue
                t[k] = draw(_value(spec))
        d[tname] = t
    tr = d.get("trajectory", {})
    if tr.get("kind") == "waypoints" and "waypoints" not in tr:  # the kind needs its path
        tr["waypoints"] = draw(_value(schema.TABLES["trajectory"][1]["waypoints"]))
    if tr.get("waypoints") and tr["waypoints"][-1]["t"] > tr.get("duration", 10.0):
        tr["duration"] = tr["waypoints"][-1]["t"]
    if tr.get("kind") == "waypoints":  # waypoints give their own attitudes: attitude is refused there
        tr.pop("attitude", None)
    if d["plant"].get("kind") == "kinematic":  # the MuJoCo plant's own fields are refused there
        d["plant"].pop("integrator", None)
        d["plant"].pop("servo_time_constant", None)
    if draw(st.booleans()):  # the table [obstacle] or the array [[obstacle]]
        free = d["plant"].get("kind") != "kinematic"  # floating ones need the MuJoCo plant
        one = _obstacle(free, listed=False)
        d["obstacle"] = draw(one | st.lists(_obstacle(free, listed=True), max_size=3).map(_distinct_names))
    ts = d["plant"].get("timestep")
    if ts is not None:
        n = draw(st.integers(1, 1000 if ts < 1e-3 else max(1, math.floor(1.0 / ts))))
        cp = n * ts
        if 0 < cp <= 1:
            d.setdefault("controller", {})["control_period"] = cp
        else:
            d["plant"].pop("timestep")
    elif draw(st.booleans()):
        d.setdefault("controller", {})["control_period"] = draw(_num(schema.TABLES["controller"][1]["control_period"]))
    return d


@FAST
@given(valid_dicts())
def test_random_valid_scenarios_round_trip(d):
    s = scenario_from_dict(d)
    assert scenario_from_dict(scenario_to_dict(s)) == s
    text = scenario_to_toml(s)
    s2 = _load_text(text)
    assert s2 == s
    # exact, including the sign of zero
    for tname in schema.TABLES:
        one, two = getattr(s, tname), getattr(s2, tname)
        for x, y in zip(one, two) if isinstance(one, tuple) else [(one, two)]:  # [[obstacle]]: each table
            for f in dataclasses.fields(x):
                assert repr(getattr(x, f.name)) == repr(getattr(y, f.name))
    assert scenario_to_toml(s2) == text


junk_scalars = (
    st.none()
    | st.booleans()
    | st.integers()
    | st.just(10**400)
    | st.just(-(10**400))
    | st.floats()
    | st.text(max_size=10)
    | st.binary(max_size=5)
    | st.sampled_from(["qp", "RK4", "rk4", "hold", "circle", "ms", "", " "])
)
junk = st.recursive(
    junk_scalars,
    lambda c: st.lists(c, max_size=4) | st.tuples(c, c, c) | st.dictionaries(st.text(max_size=5), c, max_size=4),
    max_leaves=8,
)
_ALL_KEYS = list(schema.TOP_KEYS) + [k for _, (_, specs) in schema.TABLES.items() for k in specs]
keys = st.sampled_from(_ALL_KEYS) | st.text(max_size=8)


@st.composite
def junk_dicts(draw):
    kind = draw(st.integers(0, 3))
    if kind == 0:  # anything at all
        return draw(junk)
    if kind == 1:  # plausible keys, junk values, junk tables
        return draw(st.dictionaries(keys, junk | st.dictionaries(keys, junk, max_size=5), max_size=6))
    if kind == 2:  # a valid dict with one field replaced by junk
        d = draw(valid_dicts())
        tname = draw(st.sampled_from(list(schema.TABLES)))
        field = draw(st.sampled_from(list(schema.TABLES[tname][1])))
        table = d.setdefault(tname, {})
        if isinstance(table, list):  # [[obstacle]]: junk in one of its tables, or the whole list
            table = table[0] if table and draw(st.booleans()) else d
            field = field if table is not d else tname
        table[field] = draw(junk)
        return d
    # a valid dict with a junk key or non-string key
    d = draw(valid_dicts())
    key = draw(st.text(max_size=8) | st.integers() | st.none())
    if draw(st.booleans()):
        d[key] = draw(junk)
    else:
        table = d.setdefault(draw(st.sampled_from(list(schema.TABLES))), {})
        (table[0] if isinstance(table, list) and table else d if isinstance(table, list) else table)[key] = draw(junk)
    return d


@FAST
@given(junk_dicts())
def test_junk_dicts_raise_only_config_error(d):
    try:
        s = scenario_from_dict(d)
    except ConfigError as e:
        assert e.field is not None and str(e)
    else:
        assert isinstance(s, Scenario)
        assert _load_text(scenario_to_toml(s)) == s


@FAST
@given(st.dictionaries(st.sampled_from(list(schema.DOTTED_KEYS)) | st.text(max_size=20), junk, max_size=4))
def test_junk_overrides_raise_only_config_error(kw):
    try:
        s = with_overrides(Scenario(), **kw)
    except ConfigError:
        pass
    else:
        assert isinstance(s, Scenario)


_VALID_TEXT = scenario_to_toml(load_scenario("sine"))
_LINES = _VALID_TEXT.splitlines()


@st.composite
def toml_texts(draw):
    kind = draw(st.integers(0, 3))
    if kind == 0:
        return draw(st.text(max_size=200))
    if kind == 1:
        return draw(st.binary(max_size=200))
    # valid text with lines dropped, duplicated, replaced or mangled
    lines = list(_LINES)
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.integers(0, 4))
        if op == 0:
            del lines[i]
        elif op == 1:
            lines.insert(i, lines[i])
        elif op == 2:
            lines[i] = draw(st.text(max_size=30))
        elif op == 3 and "=" in lines[i]:
            key = lines[i].split("=")[0]
            value = draw(
                st.sampled_from(
                    [
                        '"x"',
                        "nan",
                        "inf",
                        "-1",
                        "0",
                        "1e400",
                        "true",
                        "[1, 2]",
                        "[]",
                        "{}",
                        "{a = 1}",
                        '"RK4"',
                        "1979-05-27",
                    ]
                )
            )
            lines[i] = f"{key}= {value}"
        else:
            j = draw(st.integers(0, max(0, len(lines[i]))))
            lines[i] = lines[i][:j] + draw(st.text(max_size=5)) + lines[i][j:]
        if not lines:
            break
    return "\n".join(lines) + "\n"


@FAST
@given(toml_texts())
def test_random_text_raises_only_config_error(text):
    try:
        s = _load_text(text)
    except ConfigError as e:
        assert str(e)
    else:
        assert isinstance(s, Scenario)


def test_types_exported():
    # the dataclasses the loader builds are the ones in mjspace.scenario
    s = load_scenario("circle")
    assert isinstance(s.trajectory, Trajectory)
    assert isinstance(s.controller, ControllerSettings)
    assert isinstance(s.model, ModelSettings)
    assert isinstance(s.plant, PlantOverrides)


def test_integrator_names_match_plant():
    """The loader's list of integrator names is the one the plant maps onto MuJoCo."""
    pytest.importorskip("mujoco")
    from mjspace.sim import plant

    assert set(schema.INTEGRATORS) == set(plant.INTEGRATORS)


def test_every_number_has_a_physical_range():
    """No numeric scenario field is unbounded on either side."""
    for table, (_cls, specs) in schema.TABLES.items():
        for name, spec in specs.items():
            if spec.kind in ("float", "int", "vec3"):
                assert spec.lo is not None and spec.hi is not None, f"{table}.{name} has no range"
