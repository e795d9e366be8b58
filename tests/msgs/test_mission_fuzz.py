"""The mission parser on hostile input: a valid MissionSpec or a MissionError, nothing else.

Property tests (hypothesis, >= 500 examples each) on :func:`parse_mission` with arbitrary
text, arbitrary YAML documents, valid missions with fields replaced by arbitrary values, and
deep or wide nesting; plus the bounds and the YAML 1.2 number rules, case by case.
"""

from __future__ import annotations

import math
import time
from typing import Any

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from quad_msgs_py.errors import MissionError
from quad_msgs_py.mission import (
    KEYS,
    MAX_DEPTH,
    MAX_NODES,
    MissionSpec,
    load_catalog,
    parse_mission,
)
from tests.tiers import examples

CATALOG = load_catalog()
FUZZ = settings(
    max_examples=examples(500), deadline=None, suppress_health_check=[HealthCheck.too_slow]
)


def _outcome(text: str | bytes) -> MissionSpec | MissionError:
    """parse_mission's answer; any other exception fails the property."""
    try:
        spec = parse_mission(text, CATALOG, clearance_m=0.08)
    except MissionError as exc:
        assert str(exc) and exc.field and exc.expected, exc  # a reason naming the field
        return exc
    assert isinstance(spec, MissionSpec)
    assert all(math.isfinite(v) for v in (*spec.goal_w_m, spec.goal_yaw_rad, spec.horizon_s))
    assert 0.0 < spec.horizon_s <= 600.0 and spec.tolerance_m > 0.0
    return spec


scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=20),
    st.sampled_from([*sorted(KEYS), "sphere", "cylinder", "shaft", "center", "radius", "top"]),
)
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=6),
        st.dictionaries(
            st.one_of(st.sampled_from(sorted(KEYS)), st.text(max_size=8)), inner, max_size=6
        ),
    ),
    max_leaves=40,
)


@FUZZ
@given(st.text(max_size=300))
def test_any_text(text: str) -> None:
    _outcome(text)


@FUZZ
@given(st.binary(max_size=300))
def test_any_bytes(data: bytes) -> None:
    _outcome(data)


@FUZZ
@given(values)
def test_any_yaml_document(value: Any) -> None:
    _outcome(yaml.safe_dump(value))


@FUZZ
@given(
    st.sampled_from(["vertical", "obstacle", "well"]),
    st.dictionaries(st.sampled_from(sorted(KEYS - {"name"})), values, min_size=1, max_size=3),
)
def test_catalogue_missions_with_fields_replaced(name: str, changes: dict[str, Any]) -> None:
    _outcome(yaml.safe_dump({"name": name, **changes}))


@FUZZ
@given(
    st.lists(
        st.sampled_from(
            ["[", "]", "{", "}", "a: ", "- ", ", ", "*x", "&x ", "'", '"', "\n  ", "1e3", "#"]
        ),
        max_size=200,
    )
)
def test_bracket_soup(parts: list[str]) -> None:
    _outcome("".join(parts))


@pytest.mark.parametrize(
    "text",
    [
        "[" * 5000 + "]" * 5000,  # the 10 kB payload that killed the planner
        "{a: " * 5000,
        "- " * 5000 + "x",
        "".join(" " * i + f"k{i}:\n" for i in range(200)),
        "[{a: " * 3000,
    ],
)
def test_deep_nesting_is_refused_fast(text: str) -> None:
    started = time.perf_counter()
    with pytest.raises(
        MissionError, match=f"request: expected YAML nested at most {MAX_DEPTH} deep"
    ):
        parse_mission(text, CATALOG)
    assert time.perf_counter() - started < 0.5


def test_alias_bomb_is_refused_by_its_expanded_size() -> None:
    levels = ["a0: &a0 [x, x, x, x, x, x, x, x, x]"]
    for i in range(1, 8):
        levels.append(f"a{i}: &a{i} [" + ", ".join([f"*a{i - 1}"] * 9) + "]")
    started = time.perf_counter()
    with pytest.raises(MissionError, match=f"at most {MAX_NODES} YAML nodes"):
        parse_mission("\n".join(levels), CATALOG)
    assert time.perf_counter() - started < 0.5


def test_a_mission_of_64_obstacles_is_within_the_bounds() -> None:
    obstacles = [{"sphere": {"center": [20.0 + i, 20.0, 5.0], "radius": 0.3}} for i in range(64)]
    spec = parse_mission(
        yaml.safe_dump({"goal": [1, 0, 1], "horizon": 5, "obstacles": obstacles}), CATALOG
    )
    assert len(spec.obstacles) == 64


@pytest.mark.parametrize(
    ("text", "field", "value"),
    [
        ("{goal: [1, 0, 1], horizon: 1e1}", "horizon_s", 10.0),
        ("{goal: [1e0, 0, 1], horizon: 5}", "goal_w_m", (1.0, 0.0, 1.0)),
        ("{goal: [1, -2.5E-3, 1], horizon: 5}", "goal_w_m", (1.0, -0.0025, 1.0)),
        ("{goal: [1, 0, 1], horizon: 5, tolerance: .5}", "tolerance_m", 0.5),
        ("{goal: [1, 0, 1], horizon: 5, tolerance: 5e-1}", "tolerance_m", 0.5),
        ("{goal: [1, 0, 1], horizon: +5., order: 0o12}", "order", 10),
        ("{goal: [1, 0, 1], horizon: 0x10}", "horizon_s", 16.0),
    ],
)
def test_yaml_1_2_numbers(text: str, field: str, value: object) -> None:
    assert getattr(parse_mission(text, CATALOG), field) == value


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("{goal: [1, 0, 1], horizon: 1e308}", "horizon: expected at most 600 s, got 1e+308"),
        ("{goal: [1e3, 0, 1], horizon: 5}", "goal: expected a point inside the geofence"),
        ("{goal: [1, 0, 1], horizon: 1e309}", "horizon: expected a finite number, got inf"),
        ("{goal: [1, 0, 1], horizon: -.inf}", "horizon: expected a finite number, got -inf"),
        ("{goal: [1, 0, 1], horizon: .nan}", "horizon: expected a finite number, got nan"),
        ("{goal: [1, 0, 1], horizon: 1e3x}", "horizon: expected a number, got '1e3x'"),
        (
            "{goal: [1, 0, 1], horizon: 5, end_at_rest: yes}",
            "end_at_rest: expected true or false, got 'yes'",
        ),
        ("{goal: [1, 0, 1], horizon: 5, basis: 0777}", "basis: expected one of polynomial"),
        ("{goal: [1, 0, 1], horizon: " + "9" * 400 + "}", "horizon: expected a finite number"),
        ("{goal: [1, 0, 1], horizon: " + "9" * 5000 + "}", "request: expected YAML text"),
        ("{goal: [1, 0, 1], horizon: 5, 1: 2, a: 3}", "mission: expected only keys"),
        ("{goal: [1, 0, 1], horizon: !!python/object:os.system x}", "request: expected YAML text"),
        ("&a [*a]", "request: expected a mapping"),
    ],
)
def test_errors_name_field_expected_and_got(text: str, message: str) -> None:
    with pytest.raises(MissionError) as caught:
        parse_mission(text, CATALOG)
    assert str(caught.value).startswith(message), caught.value
