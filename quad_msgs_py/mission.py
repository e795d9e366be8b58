"""Mission requests: schema, named catalogue (config/missions.yaml), validation.

A request is YAML text (the payload of ``/quad/mission``). ``name: well`` alone loads a
catalogue mission; any other field overrides it field by field; without ``name`` the request
is a full inline spec. Every problem raises :class:`MissionError` naming the field, what was
expected and what came, and nothing else escapes :func:`parse_mission` (a property test
holds it to that).

The text is read by :class:`MissionLoader`: the YAML 1.2 core schema (``1e3``, ``1e308`` and
``-2.5E-3`` are numbers, ``yes``/``no`` are strings, ``0777`` is decimal, no timestamps or
merge keys), and bounded while the node tree is composed, before any object is built: at most
``MAX_DEPTH`` levels of nesting and ``MAX_NODES`` nodes, aliases counted as the nodes they
stand for (an alias bomb is as big as its expansion), so no payload can exhaust the stack or
the memory of the node that parses it.
"""

from __future__ import annotations

import copy
import functools
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from numpy.typing import ArrayLike, NDArray
from yaml.constructor import ConstructorError
from yaml.nodes import Node, ScalarNode

from quad_msgs_py.argv import closest_hint
from quad_msgs_py.clearance import column_clearance_m, shaft_clearance_m, sphere_clearance_m
from quad_msgs_py.errors import ConfigError, MissionError
from quad_msgs_py.overlay import config_file

__all__ = [
    "BASES",
    "KEYS",
    "MAX_DEPTH",
    "MAX_NODES",
    "MAX_OBSTACLES",
    "MAX_REQUEST_BYTES",
    "ORDER_RANGE",
    "WIND_KEYS",
    "Cylinder",
    "Geofence",
    "MissionCatalog",
    "MissionLoader",
    "MissionSpec",
    "Obstacle",
    "Shaft",
    "Sphere",
    "Vec2",
    "Vec3",
    "WindSpec",
    "build_mission",
    "flow_depth_exceeds",
    "load_catalog",
    "load_yaml",
    "obstacle_clearances_m",
    "parse_mission",
    "with_overrides",
]


BASES = ("polynomial", "laguerre", "chebyshev", "taylor")
ORDER_RANGE = (4, 30)
MAX_REQUEST_BYTES = 64 * 1024
MAX_OBSTACLES = 64
#: Nesting a mission needs: request -> obstacles -> [i] -> kind -> center -> [x, y, z] is 6.
MAX_DEPTH = 16
#: YAML nodes in one request (a 64-obstacle mission has about 900), aliases expanded.
MAX_NODES = 4096
Vec3 = tuple[float, float, float]
Vec2 = tuple[float, float]


@dataclass(frozen=True)
class Sphere:
    """A spherical obstacle [m]."""

    center_w_m: Vec3
    radius_m: float

    def clearance_m(self, pos_w_m: Vec3) -> float:
        """Signed distance from a point to the surface (negative inside)."""
        return float(sphere_clearance_m(pos_w_m, self.center_w_m, self.radius_m)[0])


@dataclass(frozen=True)
class Cylinder:
    """An infinitely tall vertical column at ``center_xy_w_m`` [m]."""

    center_xy_w_m: Vec2
    radius_m: float

    def clearance_m(self, pos_w_m: Vec3) -> float:
        """Horizontal distance from a point to the surface (negative inside)."""
        return float(column_clearance_m(pos_w_m, self.center_xy_w_m, self.radius_m)[0])


@dataclass(frozen=True)
class Shaft:
    """A vertical mineshaft: below ``top_z_m`` the vehicle must stay inside the radius."""

    center_xy_w_m: Vec2
    radius_m: float
    top_z_m: float

    def clearance_m(self, pos_w_m: Vec3) -> float:
        """Distance to the wall when below the top, +inf above it (free air)."""
        return float(shaft_clearance_m(pos_w_m, self.center_xy_w_m, self.radius_m, self.top_z_m)[0])


Obstacle = Sphere | Cylinder | Shaft


def obstacle_clearances_m(
    obstacle: Obstacle, pos_w_m: ArrayLike, shaft_top_tolerance_m: float = 0.0
) -> NDArray[np.float64]:
    """``obstacle.clearance_m`` at points ``(N, 3)``, vectorised: ``(N,)`` [m].

    ``shaft_top_tolerance_m`` lowers a shaft's top plane (config/sim.yaml: ground contact
    near the rim is no wall hit); the other kinds have no top.
    """
    if isinstance(obstacle, Sphere):
        return sphere_clearance_m(pos_w_m, obstacle.center_w_m, obstacle.radius_m)
    if isinstance(obstacle, Cylinder):
        return column_clearance_m(pos_w_m, obstacle.center_xy_w_m, obstacle.radius_m)
    return shaft_clearance_m(
        pos_w_m, obstacle.center_xy_w_m, obstacle.radius_m, obstacle.top_z_m, shaft_top_tolerance_m
    )


@dataclass(frozen=True)
class WindSpec:
    """Wind for the sim: mean drift plus gusts, optionally only above ``above_z_m``.

    ``gust_sigma_mps`` is the standard deviation of each gust component and
    ``gust_length_m`` the turbulence length scale of the Dryden filters.
    """

    drift_w_mps: Vec3 = (0.0, 0.0, 0.0)
    gust_sigma_mps: float = 0.0
    gust_length_m: float = 5.0
    above_z_m: float | None = None


@dataclass(frozen=True)
class Geofence:
    """Axis-aligned box the vehicle and every goal must stay in [m, world]."""

    min_w_m: Vec3 = (-50.0, -50.0, -20.0)
    max_w_m: Vec3 = (50.0, 50.0, 30.0)

    def contains(self, pos_w_m: Vec3) -> bool:
        return all(
            lo <= p <= hi for p, lo, hi in zip(pos_w_m, self.min_w_m, self.max_w_m, strict=True)
        )


@dataclass(frozen=True)
class MissionSpec:
    """A validated mission (docs/design.md#the-papers-missions)."""

    name: str
    goal_w_m: Vec3
    goal_yaw_rad: float
    horizon_s: float
    tolerance_m: float = 0.25
    obstacles: tuple[Obstacle, ...] = ()
    basis: str = "laguerre"
    order: int | None = None
    safety_margin_m: float = 0.0
    end_at_rest: bool = True
    wind: WindSpec = field(default_factory=WindSpec)
    #: the vehicle starts at rest on a pad under its start (the sim's ground contact), not in
    #: hover: the plan begins with a vertical take-off (quad_planner), the LQR holds the
    #: plan's clock and its integrator until lift-off (quad_lqr/takeoff.py)
    start_on_ground: bool = False

    @property
    def goal_output(self) -> tuple[float, float, float, float]:
        """Terminal flat output ``(x, y, z, psi)``."""
        return (*self.goal_w_m, self.goal_yaw_rad)


@dataclass(frozen=True)
class MissionCatalog:
    """Named missions plus the defaults and geofence of ``config/missions.yaml``."""

    missions: Mapping[str, Mapping[str, Any]]
    defaults: Mapping[str, Any]
    geofence: Geofence


# --- YAML 1.2 core schema, bounded ------------------------------------------------------

_INT_RE = re.compile(r"[-+]?[0-9]+|0o[0-7]+|0x[0-9a-fA-F]+")
_FLOAT_RE = re.compile(
    r"[-+]?(\.[0-9]+|[0-9]+(\.[0-9]*)?)([eE][-+]?[0-9]+)?"
    r"|[-+]?\.(inf|Inf|INF)|\.(nan|NaN|NAN)"
)
_CORE_RESOLVERS: list[tuple[str, re.Pattern[str], str]] = [
    ("tag:yaml.org,2002:null", re.compile(r"~|null|Null|NULL|"), "~nN"),
    ("tag:yaml.org,2002:bool", re.compile(r"true|True|TRUE|false|False|FALSE"), "tTfF"),
    ("tag:yaml.org,2002:int", re.compile(_INT_RE.pattern), "-+0123456789"),
    ("tag:yaml.org,2002:float", re.compile(_FLOAT_RE.pattern), "-+.0123456789"),
]


class MissionLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` with the YAML 1.2 core schema and bounds on depth and node count."""

    def __init__(self, stream: str | bytes) -> None:
        super().__init__(stream)
        self._depth = 0
        self._nodes = 0
        self._sizes: dict[int, int] = {}  # id(node) -> nodes in its subtree (for aliases)

    def _count(self, n: int) -> None:
        self._nodes += n
        if self._nodes > MAX_NODES:
            raise MissionError(
                "request", f"at most {MAX_NODES} YAML nodes", f"more than {MAX_NODES}"
            )

    def compose_node(self, parent: Node | None, index: Any) -> Node | None:
        if self.check_event(yaml.AliasEvent):
            anchor = self.peek_event().anchor  # type: ignore[no-untyped-call]
            target = self.anchors.get(anchor)
            if target is not None:  # an unknown anchor is the composer's error below
                self._count(self._sizes.get(id(target), 1))
            return super().compose_node(parent, index)
        self._depth += 1
        if self._depth > MAX_DEPTH:
            raise MissionError(
                "request", f"YAML nested at most {MAX_DEPTH} deep", f"more than {MAX_DEPTH} levels"
            )
        before = self._nodes
        self._count(1)
        node: Node | None = super().compose_node(parent, index)
        self._depth -= 1
        self._sizes[id(node)] = self._nodes - before
        return node

    def construct_yaml_int(self, node: ScalarNode) -> int:
        text = str(self.construct_scalar(node))
        sign = -1 if text.startswith("-") else 1
        digits = text.lstrip("+-")
        try:
            if digits.startswith("0o"):
                return sign * int(digits[2:], 8)
            if digits.startswith("0x"):
                return sign * int(digits[2:], 16)
            return sign * int(digits, 10)
        except ValueError as exc:  # e.g. more digits than Python converts
            problem = f"integer {text[:40]!r}: {exc}"
            raise ConstructorError(None, None, problem, node.start_mark) from None

    def construct_yaml_float(self, node: ScalarNode) -> float:
        text = str(self.construct_scalar(node))
        lowered = text.lower()
        if lowered.endswith(".inf"):
            return -math.inf if lowered.startswith("-") else math.inf
        if lowered == ".nan":
            return math.nan
        return float(text)


MissionLoader.yaml_implicit_resolvers = {}
for _tag, _regexp, _first in _CORE_RESOLVERS:
    # the resolver matches at the start only: anchor the whole scalar
    _whole = re.compile(f"^(?:{_regexp.pattern})$")
    MissionLoader.add_implicit_resolver(_tag, _whole, list(_first))
MissionLoader.add_constructor("tag:yaml.org,2002:int", MissionLoader.construct_yaml_int)
MissionLoader.add_constructor("tag:yaml.org,2002:float", MissionLoader.construct_yaml_float)
for _tag in ("tag:yaml.org,2002:timestamp", "tag:yaml.org,2002:merge"):
    MissionLoader.yaml_constructors.pop(_tag, None)


_TOKEN_START = set("[{,:-?")


def flow_depth_exceeds(text: str, limit: int) -> bool:
    """True if flow collections (``[``, ``{``) nest deeper than ``limit`` outside quotes.

    PyYAML's scanner looks ahead over every open flow collection for a possible simple key,
    which is quadratic in the nesting (0.7 s for a 10 kB ``[[[[...``): this linear pre-scan
    refuses such text before the scanner sees it. It follows YAML closely enough for that:
    quotes open a scalar only where a token starts, brackets count inside flow collections or
    where a token starts, and ``#`` after a blank starts a comment.
    """
    depth = 0
    quote = ""
    prev = "\n"  # the previous character that is not a blank
    last = "\n"  # the previous character
    i = 0
    n = len(text)
    while i < n:
        c = text[i]
        if quote:
            if c == "\\" and quote == '"':
                i += 2
                continue
            if c == quote:
                if quote == "'" and i + 1 < n and text[i + 1] == "'":
                    i += 2  # '' is a quote inside a single-quoted scalar
                    continue
                quote = ""
                prev = c
        elif c == "#" and last in " \t\n":
            while i < n and text[i] != "\n":
                i += 1
            last = prev = "\n"
            continue
        elif c in "'\"" and (prev in _TOKEN_START or prev == "\n" or last in " \t"):
            quote = c
        elif c in "[{" and (depth > 0 or prev in _TOKEN_START or prev == "\n" or last in " \t"):
            depth += 1
            if depth > limit:
                return True
        elif c in "]}" and depth > 0:
            depth -= 1
        if c not in " \t":
            prev = c
        last = c
        i += 1
    return False


def load_yaml(text: str | bytes) -> Any:
    """One YAML document by :class:`MissionLoader`; YAML errors as ``yaml.YAMLError``.

    Raises :class:`MissionError` when the text nests deeper than ``MAX_DEPTH`` or has more
    than ``MAX_NODES`` nodes.
    """
    if isinstance(text, str) and flow_depth_exceeds(text, MAX_DEPTH):
        raise MissionError(
            "request", f"YAML nested at most {MAX_DEPTH} deep", f"more than {MAX_DEPTH} levels"
        )
    loader = MissionLoader(text)
    try:
        return loader.get_single_data()
    finally:
        loader.dispose()


def _keys(keys: set[Any]) -> list[str]:
    """Unknown keys for a message: any YAML scalar can be a key, so sort them as text."""
    return sorted(repr(k) if not isinstance(k, str) else k for k in keys)


KEYS = {
    "name",
    "goal",
    "horizon",
    "tolerance",
    "obstacles",
    "basis",
    "order",
    "safety_margin",
    "end_at_rest",
    "wind",
    "start_on_ground",
}
WIND_KEYS = {"drift", "gust_sigma", "gust_length", "above_z"}


def _float(value: object, fieldname: str, *, positive: bool = False, nonneg: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise MissionError(fieldname, "a number", value)
    try:
        out = float(value)
    except OverflowError:  # an integer beyond the float range
        raise MissionError(fieldname, "a finite number", value) from None
    if not math.isfinite(out):
        raise MissionError(fieldname, "a finite number", value)
    if positive and out <= 0.0:
        raise MissionError(fieldname, "a positive number", value)
    if nonneg and out < 0.0:
        raise MissionError(fieldname, "a non-negative number", value)
    return out


def _vector(value: object, fieldname: str, sizes: tuple[int, ...]) -> tuple[float, ...]:
    if not isinstance(value, list | tuple) or len(value) not in sizes:
        wanted = " or ".join(str(s) for s in sizes)
        raise MissionError(fieldname, f"a list of {wanted} numbers", value)
    return tuple(_float(v, f"{fieldname}[{i}]") for i, v in enumerate(value))


def _mapping(value: object, fieldname: str) -> Mapping[str, Any]:
    if not isinstance(value, Mapping):
        raise MissionError(fieldname, "a mapping", value)
    return value


def _obstacle(item: object, index: int) -> Obstacle:
    where = f"obstacles[{index}]"
    body = _mapping(item, where)
    if len(body) != 1:
        raise MissionError(where, "one of {sphere: ...}, {cylinder: ...}, {shaft: ...}", item)
    kind, spec_raw = next(iter(body.items()))
    spec = _mapping(spec_raw, f"{where}.{kind}")
    allowed = {"sphere": {"center", "radius"}, "cylinder": {"center", "radius"}}
    allowed["shaft"] = {"center", "radius", "top"}
    if kind not in allowed:
        raise MissionError(where, "an obstacle kind sphere, cylinder or shaft", kind)
    unknown = set(spec) - allowed[kind]
    if unknown:
        raise MissionError(f"{where}.{kind}", f"only keys {sorted(allowed[kind])}", _keys(unknown))
    for key in allowed[kind]:
        if key not in spec:
            raise MissionError(f"{where}.{kind}.{key}", "a value (required)", None)
    radius = _float(spec["radius"], f"{where}.{kind}.radius", positive=True)
    if kind == "sphere":
        c3 = _vector(spec["center"], f"{where}.sphere.center", (3,))
        return Sphere((c3[0], c3[1], c3[2]), radius)
    c2 = _vector(spec["center"], f"{where}.{kind}.center", (2,))
    if kind == "cylinder":
        return Cylinder((c2[0], c2[1]), radius)
    return Shaft((c2[0], c2[1]), radius, _float(spec["top"], f"{where}.shaft.top"))


def _wind(value: object) -> WindSpec:
    body = _mapping(value, "wind")
    unknown = set(body) - WIND_KEYS
    if unknown:
        raise MissionError("wind", f"only keys {sorted(WIND_KEYS)}", _keys(unknown))
    drift = _vector(body.get("drift", [0.0, 0.0, 0.0]), "wind.drift", (3,))
    above = body.get("above_z")
    return WindSpec(
        drift_w_mps=(drift[0], drift[1], drift[2]),
        gust_sigma_mps=_float(body.get("gust_sigma", 0.0), "wind.gust_sigma", nonneg=True),
        gust_length_m=_float(body.get("gust_length", 5.0), "wind.gust_length", positive=True),
        above_z_m=None if above is None else _float(above, "wind.above_z"),
    )


def build_mission(
    fields: Mapping[str, Any],
    *,
    name: str,
    geofence: Geofence,
    clearance_m: float = 0.0,
) -> MissionSpec:
    """Validate a merged field mapping into a :class:`MissionSpec`.

    ``clearance_m`` (the vehicle radius) is added to ``safety_margin`` when checking that
    the goal is not inside an obstacle.
    """
    unknown = set(fields) - KEYS
    if unknown:
        raise MissionError("mission", f"only keys {sorted(KEYS)}", _keys(unknown))
    for required in ("goal", "horizon"):
        if required not in fields:
            raise MissionError(required, "a value (required for an inline mission)", None)
    goal = _vector(fields["goal"], "goal", (3, 4))
    horizon = _float(fields["horizon"], "horizon", positive=True)
    if horizon > 600.0:
        raise MissionError("horizon", "at most 600 s", horizon)
    tolerance = _float(fields.get("tolerance", 0.25), "tolerance", positive=True)
    margin = _float(fields.get("safety_margin", 0.0), "safety_margin", nonneg=True)
    basis = fields.get("basis", "laguerre")
    if basis not in BASES:
        raise MissionError("basis", f"one of {', '.join(BASES)}", basis)
    order_raw = fields.get("order")
    order: int | None = None
    if order_raw is not None:
        if isinstance(order_raw, bool) or not isinstance(order_raw, int):
            raise MissionError("order", "an integer", order_raw)
        if not ORDER_RANGE[0] <= order_raw <= ORDER_RANGE[1]:
            raise MissionError(
                "order", f"an integer in [{ORDER_RANGE[0]}, {ORDER_RANGE[1]}]", order_raw
            )
        order = order_raw
    end_at_rest = fields.get("end_at_rest", True)
    if not isinstance(end_at_rest, bool):
        raise MissionError("end_at_rest", "true or false", end_at_rest)
    start_on_ground = fields.get("start_on_ground", False)
    if not isinstance(start_on_ground, bool):
        raise MissionError("start_on_ground", "true or false", start_on_ground)
    obstacles_raw = fields.get("obstacles", []) or []
    if not isinstance(obstacles_raw, list):
        raise MissionError("obstacles", "a list", obstacles_raw)
    if len(obstacles_raw) > MAX_OBSTACLES:
        raise MissionError("obstacles", f"at most {MAX_OBSTACLES} obstacles", len(obstacles_raw))
    obstacles = tuple(_obstacle(item, i) for i, item in enumerate(obstacles_raw))
    wind = _wind(fields["wind"]) if fields.get("wind") is not None else WindSpec()

    goal_w = (goal[0], goal[1], goal[2])
    if not geofence.contains(goal_w):
        raise MissionError(
            "goal",
            f"a point inside the geofence {geofence.min_w_m}..{geofence.max_w_m}",
            list(goal),
        )
    inflate = clearance_m + margin
    for i, obstacle in enumerate(obstacles):
        if isinstance(obstacle, Shaft) and not obstacle.radius_m > inflate:
            # the vehicle's sphere plus the margin cannot pass the shaft at all: no plan
            # exists, whatever the goal (the mission is refused, never shrunk to fit)
            raise MissionError(
                f"obstacles[{i}].radius",
                f"a shaft wider than the vehicle's collision radius + safety_margin "
                f"({clearance_m:.3f} + {margin:.3f} = {inflate:.3f} m)",
                obstacle.radius_m,
            )
        if obstacle.clearance_m(goal_w) < inflate:
            raise MissionError(
                "goal", f"a point at least {inflate:.3f} m clear of obstacles[{i}]", list(goal)
            )
    return MissionSpec(
        name=name,
        goal_w_m=goal_w,
        goal_yaw_rad=goal[3] if len(goal) == 4 else 0.0,
        horizon_s=horizon,
        tolerance_m=tolerance,
        obstacles=obstacles,
        basis=str(basis),
        order=order,
        safety_margin_m=margin,
        end_at_rest=end_at_rest,
        wind=wind,
        start_on_ground=start_on_ground,
    )


#: a request that is one word (a mission name, possibly misspelt), not a YAML mapping
_BARE_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.-]*")


def _known_names(catalog: MissionCatalog, name: str) -> str:
    """``a catalogue mission (a, b, c)``, with the closest name when one is close."""
    known = sorted(catalog.missions)
    return f"a catalogue mission ({', '.join(known)}{closest_hint(name, known)})"


def parse_mission(
    text: str | bytes, catalog: MissionCatalog, *, clearance_m: float = 0.0
) -> MissionSpec:
    """Parse and validate one ``/quad/mission`` payload."""
    size = len(text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text)
    if size > MAX_REQUEST_BYTES:
        raise MissionError("request", f"at most {MAX_REQUEST_BYTES} bytes", f"{size} bytes")
    try:
        raw = load_yaml(text)
    except yaml.YAMLError as exc:
        problem = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MissionError("request", "YAML text", f"unparsable YAML ({problem})") from None
    if isinstance(raw, str) and raw in catalog.missions:
        raw = {"name": raw}  # `data: 'well'` is accepted as shorthand for `name: well`
    elif isinstance(raw, str) and _BARE_NAME.fullmatch(raw.strip()):
        # a word that is no catalogue name: say which names there are, not "a mapping"
        raise MissionError("name", _known_names(catalog, raw.strip()), raw.strip())
    body = _mapping(raw, "request")
    fields: dict[str, Any] = dict(catalog.defaults)
    name = body.get("name")
    if name is not None:
        if not isinstance(name, str):
            raise MissionError("name", "a string", name)
        if name in catalog.missions:
            fields.update(catalog.missions[name])
        elif "goal" not in body:
            raise MissionError("name", _known_names(catalog, name) + " or an inline spec", name)
    fields.update({k: v for k, v in body.items() if k != "name"})
    return build_mission(
        fields,
        name=name if isinstance(name, str) else "inline",
        geofence=catalog.geofence,
        clearance_m=clearance_m,
    )


def parse_obstacles(text: str | bytes) -> tuple[Obstacle, ...]:
    """Parse and validate one ``/quad/obstacles`` payload: a YAML list in the mission's
    ``obstacles`` schema, with the same checks and messages (an empty text or list: none)."""
    size = len(text.encode("utf-8", "surrogatepass") if isinstance(text, str) else text)
    if size > MAX_REQUEST_BYTES:
        raise MissionError("obstacles", f"at most {MAX_REQUEST_BYTES} bytes", f"{size} bytes")
    try:
        raw = load_yaml(text)
    except yaml.YAMLError as exc:
        problem = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise MissionError("obstacles", "YAML text", f"unparsable YAML ({problem})") from None
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise MissionError("obstacles", "a YAML list of obstacles", raw)
    if len(raw) > MAX_OBSTACLES:
        raise MissionError("obstacles", f"at most {MAX_OBSTACLES} obstacles", len(raw))
    return tuple(_obstacle(item, i) for i, item in enumerate(raw))


def load_catalog(path: Path | str | None = None) -> MissionCatalog:
    """Load ``config/missions.yaml`` (or ``path``); every entry is validated on load (once
    per distinct text of the file: parsing and validating it took 6 ms a call)."""
    path = Path(path) if path is not None else config_file("missions.yaml")
    try:
        text = path.read_text()
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read missions: {exc}") from exc
    return copy.deepcopy(_catalog(text, str(path)))


@functools.lru_cache(maxsize=16)
def _catalog(text: str, path: str) -> MissionCatalog:
    try:
        raw = load_yaml(text)
    except (yaml.YAMLError, MissionError) as exc:
        raise ConfigError(f"{path}: cannot read missions: {exc}") from exc
    if not isinstance(raw, dict) or not isinstance(raw.get("missions"), dict):
        raise ConfigError(f"{path}: expected a mapping with a 'missions' mapping")
    fence_raw = raw.get("geofence", {}) or {}
    try:
        lo = _vector(fence_raw.get("min", [-50, -50, -20]), "geofence.min", (3,))
        hi = _vector(fence_raw.get("max", [50, 50, 30]), "geofence.max", (3,))
        geofence = Geofence((lo[0], lo[1], lo[2]), (hi[0], hi[1], hi[2]))
        catalog = MissionCatalog(raw["missions"], raw.get("defaults", {}) or {}, geofence)
        for mission_name, body in catalog.missions.items():
            build_mission({**catalog.defaults, **body}, name=mission_name, geofence=geofence)
    except MissionError as exc:
        raise ConfigError(f"{path}: {exc}") from exc
    return catalog


def on_the_ground(text: str) -> str:
    """The request ``text`` (a catalogue name or an inline mapping) with
    ``start_on_ground: true`` (``quad run --start-on-ground``); unparsable text comes back as
    it is, for :func:`parse_mission` to reject with its reason."""
    try:
        raw = load_yaml(text)
    except yaml.YAMLError:
        return text
    if isinstance(raw, str):
        raw = {"name": raw.strip()}
    if not isinstance(raw, Mapping):
        return text
    body = {**raw, "start_on_ground": True}
    return yaml.safe_dump(body, default_flow_style=True, sort_keys=False).strip()


def with_overrides(spec: MissionSpec, **changes: Any) -> MissionSpec:
    """A copy of ``spec`` with dataclass fields replaced (for tests and benchmarks)."""
    return replace(spec, **changes)
