"""The configuration machinery: options with their rule, validation, and building from tables.

Every section of a scenario (and every part that a section configures) is a frozen dataclass
whose fields are declared with :func:`option`: the default, a one-line doc with the unit, and
the rule (range, choices, list length). The rule is checked once, when the dataclass is made,
whoever makes it (a scenario file, an override from the API or the command line, or Python code
calling the constructor), and a value that breaks it raises one :class:`ScenarioError` that
names the file, the key, the value and what is allowed. Lists become tuples, so a validated
configuration cannot be changed in place: a change goes through a new, validated object.

This module imports nothing heavy (no pybullet, no CasADi), so that loading and checking a
scenario is fast and prints nothing.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from dataclasses import field
from typing import Any
from collections.abc import Callable, Iterable

import numpy as np

from bullet_swarm import registry
from bullet_swarm.airframes import airframe_names

#: Values longer than this are abbreviated in messages.
MESSAGE_VALUE_CHARS = 200
#: The file named by errors of objects made in Python rather than read from a file.
PYTHON_SOURCE = "<python>"


def show(value) -> str:
    """A value as a message shows it: tuples as the lists a TOML file writes, at most
    :data:`MESSAGE_VALUE_CHARS` characters."""
    text = repr(_as_lists(value))
    if len(text) > MESSAGE_VALUE_CHARS:
        text = text[:MESSAGE_VALUE_CHARS - 5] + " ...]" if text[0] == "[" else \
            text[:MESSAGE_VALUE_CHARS - 4] + " ..."
    return text


def _as_lists(value):
    if isinstance(value, tuple):
        return [_as_lists(v) for v in value]
    return value


class ScenarioError(ValueError):
    """A configuration value that is not allowed: names the file, the key, the value and the
    rule, in one line."""

    def __init__(self, file, key: str, value, allowed: str, owner: str | None = None):
        self.file, self.key, self.value, self.allowed = str(file), key, value, allowed
        text = value if key in ("(file)", "(syntax)") and isinstance(value, str) else show(value)
        # Made in Python, the error names the class (MPCConfig.N); read from a file, the key.
        shown = f"{owner}.{key}" if owner and self.file == PYTHON_SOURCE else key
        super().__init__(f"{self.file}: {shown} = {text}: {allowed}".replace("\n", " "))

    def within(self, file, prefix: str = "") -> ScenarioError:
        """The same error, reported against ``file`` with ``prefix`` before the key."""
        return ScenarioError(file, prefix + self.key, self.value, self.allowed)


def option(default, doc: str = "", *, lo=None, hi=None, lo_open: bool = False,
           choices: Iterable | Callable[[], Iterable] | None = None,
           length: int | None = None) -> Any:
    """A dataclass field with its documentation and rule kept beside it.

    ``choices`` may be a callable returning the allowed values (a registry's names), so that
    what a user registers is allowed too. List defaults are given as tuples (immutable)."""
    meta = {"doc": doc, "lo": lo, "hi": hi, "lo_open": lo_open, "choices": choices,
            "length": length}
    if isinstance(default, list):
        default = _as_tuple(default)
    return field(default=default, metadata=meta)


def _as_tuple(value):
    if isinstance(value, list):
        return tuple(_as_tuple(v) for v in value)
    return value


def choices_of(meta) -> tuple:
    """The allowed values of an option (resolving a registry's callable)."""
    c = meta.get("choices")
    return tuple(c() if callable(c) else c) if c is not None else ()


def describe_rule(meta, typ) -> str:
    """The rule of an option in words ("must be a number in (0.0, 60.0]")."""
    allowed = choices_of(meta)
    if allowed:
        return "must be one of " + ", ".join(repr(c) for c in allowed)
    lo, hi = meta.get("lo"), meta.get("hi")
    name = {int: "an integer", float: "a number", str: "a string", bool: "true or false"}.get(
        typ, "a value")
    if lo is not None and hi is not None:
        return f"must be {name} in {'(' if meta.get('lo_open') else '['}{lo}, {hi}]"
    if lo is not None:
        return f"must be {name} {'>' if meta.get('lo_open') else '>='} {lo}"
    if hi is not None:
        return f"must be {name} <= {hi}"
    return f"must be {name}"


def check_scalar(key: str, value, typ, meta):
    """``value`` checked against type ``typ`` and the rule ``meta``; ints become floats where a
    float is asked for. Raises ScenarioError (file :data:`PYTHON_SOURCE`)."""
    file = PYTHON_SOURCE
    if typ is bool:
        if not isinstance(value, bool):
            raise ScenarioError(file, key, value, "must be true or false")
        return value
    if typ is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ScenarioError(file, key, value, describe_rule(meta, int))
    elif typ is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ScenarioError(file, key, value, describe_rule(meta, float))
        if not math.isfinite(value):
            raise ScenarioError(file, key, value, "must be a finite number")
        value = float(value)
    elif typ is str and not isinstance(value, str):
        raise ScenarioError(file, key, value, describe_rule(meta, str))
    allowed = choices_of(meta)
    if allowed:
        try:
            ok = value in allowed
        except TypeError:  # unhashable or incomparable
            ok = False
        if not ok:
            raise ScenarioError(file, key, value, describe_rule(meta, typ))
    lo, hi = meta.get("lo"), meta.get("hi")
    if (lo is not None and (value < lo or (meta.get("lo_open") and value == lo))) or \
            (hi is not None and value > hi):
        raise ScenarioError(file, key, value, describe_rule(meta, typ))
    return value


def plain(value):
    """``value`` with numpy scalars and arrays made plain Python (``np.int64(3)`` → ``3``, a
    1-D array → a list of numbers), so that Python code may pass what numpy computed and the
    saved scenario stays plain JSON; anything else is returned as it is, for the rule to judge
    (a complex number or an object array is still refused)."""
    if isinstance(value, (np.generic, np.ndarray)):
        return value.tolist()
    return value


def check_value(key: str, value, typ, meta):
    """A field's value checked and normalised: scalars by :func:`check_scalar`, lists and
    tuples element by element into tuples (``tuple[float, ...]``, or rows of 3 for
    ``tuple[tuple[float, ...], ...]``); numpy values first made plain (:func:`plain`)."""
    value = plain(value)
    if typing.get_origin(typ) is tuple:
        inner = typing.get_args(typ)[0]
        if not isinstance(value, (list, tuple)):
            raise ScenarioError(PYTHON_SOURCE, key, value, "must be a list")
        if meta.get("length") is not None and len(value) != meta["length"]:
            raise ScenarioError(PYTHON_SOURCE, key, value,
                                f"must be a list of {meta['length']} values")
        if typing.get_origin(inner) is tuple:
            leaf = typing.get_args(inner)[0]
            rows = []
            for i, row in enumerate(value):
                row = plain(row)
                if not isinstance(row, (list, tuple)) or len(row) != 3:
                    raise ScenarioError(PYTHON_SOURCE, f"{key}[{i}]", row,
                                        "must be a list [x, y, z]")
                rows.append(tuple(check_scalar(f"{key}[{i}]", plain(x), leaf, {}) for x in row))
            return tuple(rows)
        return tuple(check_scalar(f"{key}[{i}]", plain(x), inner, meta)
                     for i, x in enumerate(value))
    if isinstance(typ, type) and dataclasses.is_dataclass(typ):
        if not isinstance(value, typ):
            raise ScenarioError(PYTHON_SOURCE, key, value, f"must be a {typ.__name__}")
        return value
    if typ in (bool, int, float, str):
        return check_scalar(key, value, typ, meta)
    return value


def config_fields(cls) -> dict[str, dataclasses.Field]:
    """The fields of a configuration dataclass a file may set (internal ones left out)."""
    return {f.name: f for f in dataclasses.fields(cls) if not f.metadata.get("internal")}


def validate(obj) -> None:
    """Check and normalise every field of the frozen dataclass ``obj`` in place (call from
    ``__post_init__``). Raises ScenarioError naming the field."""
    hints = typing.get_type_hints(type(obj))
    for name, f in config_fields(type(obj)).items():
        value = getattr(obj, name)
        checked = check_value(name, value, hints[name], f.metadata)
        if checked is not value:
            object.__setattr__(obj, name, checked)


class Section:
    """Base of the configuration dataclasses: validated when made (see :func:`validate`)."""

    def __post_init__(self) -> None:
        try:
            validate(self)
        except ScenarioError as err:
            raise ScenarioError(err.file, err.key, err.value, err.allowed,
                                owner=type(self).__name__) from None


def build(cls, table, file, prefix: str = "", extra: dict | None = None,
          taken: tuple = ()):
    """Make dataclass ``cls`` from a TOML table: unknown keys, types and ranges are errors
    reported against ``file``, keys prefixed with ``prefix`` (e.g. ``"mpc."``). Fields that
    are configuration dataclasses themselves are built from their own sub-tables; ``extra``
    gives values already built (e.g. the curve), ``taken`` those of its keys that came out of
    this same table (so the list of allowed keys names them)."""
    if not isinstance(table, dict):
        raise ScenarioError(file, prefix.rstrip(".") or "(file)", table, "must be a table")
    hints = typing.get_type_hints(cls)
    fields = config_fields(cls)
    extra = extra or {}
    for key in table:
        moved = MOVED_KEYS.get(prefix + str(key))
        if moved is not None and key not in fields:
            raise ScenarioError(file, prefix + str(key), table[key],
                                f"this key has moved: write {moved} instead")
        if key not in fields or key in extra:
            raise ScenarioError(file, prefix + str(key), table[key],
                                "unknown key; allowed keys: " + ", ".join(
                                    k for k in fields if k not in extra or k in taken))
    kwargs = dict(extra)
    for name in fields:
        if name in table:
            typ = hints[name]
            if dataclasses.is_dataclass(typ):
                kwargs[name] = build(typ, table[name], file, f"{prefix}{name}.")
            else:
                kwargs[name] = table[name]
    try:
        return cls(**kwargs)
    except ScenarioError as err:
        if err.file != PYTHON_SOURCE:  # from a nested section: already placed
            raise
        raise err.within(file, prefix) from None


def to_table(obj) -> dict:
    """A configuration dataclass as a plain TOML-like dict (tuples as lists), internal fields
    left out."""
    out = {}
    for name in config_fields(type(obj)):
        value = getattr(obj, name)
        if dataclasses.is_dataclass(value):
            out[name] = to_table(value)
        else:
            out[name] = _as_lists(value)
    return out


# ----------------------------------------------------------------------------- the sections
# Each section is what the part it configures takes (the MPC takes MPCConfig, the avoidance
# methods AvoidanceConfig, ...): every default is written here, once. The curve (its kind's
# dataclass, bullet_swarm.method.curves) and the downwash (DownwashParams,
# bullet_swarm.physics.downwash.params) are sections defined with their parts.

def registry_choices(table: registry.Registry) -> Callable[[], tuple]:
    """The names of a registry, read when a value is checked (so user registrations count)."""
    return table.names


#: ``mpc.solver``'s default: the solver chosen by the swarm's size
#: (bullet_swarm/method/solvers.py ``for_swarm``).
AUTO_SOLVER = "auto"


def solver_names() -> tuple[str, ...]:
    """``mpc.solver``'s choices: ``auto``, then the registered solvers (read when a value is
    checked, so user registrations count)."""
    return (AUTO_SOLVER, *registry.SOLVERS.names())


#: The off-screen renderers (bullet_swarm.output.render.backend implements them).
RENDERERS = ("auto", "egl", "tiny")
#: Largest MPC weight: beyond it the QP's conditioning defeats the solvers' tolerances.
MAX_WEIGHT = 1e6
#: Most agents in one scenario (a run of 4096 quadrotors with particles needs ~12 GB).
MAX_AGENTS = 4096


@dataclasses.dataclass(frozen=True)
class AgentsConfig(Section):
    """``[agents]``: how many, their ORCA radius and where they start."""

    count: int = option(8, "number of agents (the log's memory bounds it with the duration: "
                        "bullet_swarm.scenario.MAX_LOG_BYTES)", lo=1, hi=MAX_AGENTS)
    radius_m: float = option(0.1, "radius used by ORCA (sphere or cylinder), m", lo=0.0,
                             hi=2.0, lo_open=True)
    s0: tuple[float, ...] = option((), "start curve parameters, rad (one per agent); empty: "
                                   "evenly spaced, shifted by s_offset_rad")
    s_offset_rad: float = option(0.0, "shift of the evenly spaced start parameters, rad")
    positions_m: tuple[tuple[float, ...], ...] = option(
        (), "explicit start positions [[x, y, z], ...], m; overrides s0")
    start_offset_m: tuple[float, ...] = option((0.0, 0.0, 0.0), "offset added to every start "
                                               "position, m", length=3)
    direction: tuple[int, ...] = option((1,), "direction of travel along the curve, +1 or -1: "
                                        "one value for all agents or one per agent",
                                        choices=(1, -1))
    jitter_m: float = option(0.0, "std. dev. of a seeded random perturbation of the starts, m",
                             lo=0.0, hi=1.0)
    s_spread_rad: float = option(0.0, "half-width w of a seeded uniform draw added to each "
                                 "agent's start curve parameter on its own, rad: the seed "
                                 "samples each start phase from [s - w, s + w] (0: none; "
                                 "starts on the curve only, not agents.positions_m)", lo=0.0,
                                 hi=math.pi)
    airframe: tuple[str, ...] = option(("crazyflie21",), "airframe of the quadrotor model: "
                                       "one name for all agents or one per agent "
                                       "(bullet_swarm/airframes.py AIRFRAMES); "
                                       "radius_m is a Crazyflie 2.1's ORCA radius, another "
                                       "airframe's scales with its footprint",
                                       choices=airframe_names)

    def __post_init__(self) -> None:
        super().__post_init__()
        n = self.count
        if len(self.airframe) not in (1, n):
            raise ScenarioError(PYTHON_SOURCE, "airframe", self.airframe,
                                f"must be one name or one per agent ({n} names)")
        if self.s0 and len(self.s0) != n:
            raise ScenarioError(PYTHON_SOURCE, "s0", self.s0, f"must list one value per agent "
                                f"({n} values, agents.count)")
        if self.positions_m and len(self.positions_m) != n:
            raise ScenarioError(PYTHON_SOURCE, "positions_m", self.positions_m,
                                f"must list one position per agent ({n}, agents.count)")
        if len(self.direction) not in (1, n):
            raise ScenarioError(PYTHON_SOURCE, "direction", self.direction,
                                f"must be one value or one per agent ({n} values)")


#: The quadrotor model's flight controllers, by the name ``quadrotor.controller`` takes
#: (bullet_swarm/models/quadrotor/flight.py builds them).
FLIGHT_CONTROLLERS = ("paper", "mellinger", "pid", "cffirmware-mellinger", "cffirmware-pid")
#: Where each tick's full-state set-point starts (``quadrotor.setpoint_anchor``):
#: ``"setpoint"``, where the last one ended (the set-point integrates the MPC's commands, as a
#: planner that streams its own trajectory to the drones does), or ``"measured"``, the state
#: the MPC planned from.
SETPOINT_ANCHORS = ("setpoint", "measured")


@dataclasses.dataclass(frozen=True)
class QuadrotorConfig(Section):
    """``[quadrotor]``: how the quadrotor model flies (docs/method.md §5.4)."""

    controller: str = option("paper", "flight controller: 'paper', the paper's acceleration "
                             "interface (geometric attitude loop); 'mellinger' or 'pid', the "
                             "Crazyflie firmware's Mellinger or cascaded PID controller with "
                             "their integral action, ours, flown by the MPC's plan as "
                             "full-state set-points; 'cffirmware-mellinger' or "
                             "'cffirmware-pid', the firmware's own through its Python bindings "
                             "(optional; physics_hz = 500; the PID one agent)",
                             choices=FLIGHT_CONTROLLERS)
    setpoint_anchor: str = option("setpoint", "with a full-state controller, where each tick's "
                                  "set-point starts: 'setpoint', where the last one ended "
                                  "(the set-point integrates the MPC's commands, leashed to "
                                  "the drone: flight.LEASH_M, LEASH_MPS), or 'measured', the state "
                                  "the MPC planned from (the controller's integral then sees "
                                  "one tick's error only)",
                                  choices=SETPOINT_ANCHORS)


@dataclasses.dataclass(frozen=True)
class FieldConfig(Section):
    """``[field]``: the vector field the agents follow (docs/method.md §2)."""

    v_r_mps: float = option(0.1, "field speed |Φ|, m/s (paper: 0.1)", lo=0.0, hi=10.0,
                            lo_open=True)
    k_f_per_m: float = option(30.0, "convergence gain k_f of G = (2/π)atan(k_f D), 1/m "
                              "(ours; the paper does not give it)", lo=0.0, hi=1e4,
                              lo_open=True)
    v_r_spread: float = option(0.0, "relative half-width w of a seeded uniform draw of the "
                               "field speed: the run flies v_r_mps x (1 + u), u drawn by the "
                               "seed from [-w, w] (0: v_r_mps itself)", lo=0.0, hi=0.9)


@dataclasses.dataclass(frozen=True)
class MPCConfig(Section):
    """``[mpc]``: each agent's model-predictive controller (docs/method.md §4)."""

    T_s: float = option(0.05, "sample time, s (paper: 0.05)", lo=1e-3, hi=1.0)
    N: int = option(10, "prediction horizon, steps (paper: 10)", lo=1, hi=100)
    # Weights above 1e6 (relative to the others' 1) make the QP too ill-conditioned for the
    # solvers' tolerances: Q = 1e300 failed half the solves.
    Q: tuple[float, ...] = option((1.0,) * 6, "diagonal of the state weight [px py pz vx vy "
                                  "vz] (paper: identity)", lo=0.0, hi=MAX_WEIGHT, length=6)
    R: tuple[float, ...] = option((1.0,) * 3, "diagonal of the input weight (paper: "
                                  "identity)", lo=0.0, hi=MAX_WEIGHT, length=3)
    dR: tuple[float, ...] = option((1.0,) * 3, "diagonal of the input-rate weight (ours: "
                                   "identity)", lo=0.0, hi=MAX_WEIGHT, length=3)
    u_max_mps2: float = option(1.0, "acceleration bound per axis, |u| <= u_max, m/s^2 (ours)",
                               lo=0.0, hi=100.0, lo_open=True)
    v_max_mps: float = option(0.5, "velocity bound per axis, |v| <= v_max, m/s (ours)",
                              lo=0.0, hi=20.0, lo_open=True)
    solver: str = option(AUTO_SOLVER, "QP solver, or ipopt as in the paper; auto: daqp, or "
                         "batched from bullet_swarm.method.solvers.BATCHED_FROM_AGENTS agents "
                         "(the faster of the two at the swarm's size, the same commands to "
                         "the solvers' tolerance)", choices=solver_names)
    slack_l1: float = option(1e3, "linear weight of the ORCA slacks", lo=0.0, hi=MAX_WEIGHT,
                             lo_open=True)
    slack_l2: float = option(1e4, "quadratic weight of the ORCA slacks", lo=0.0, hi=MAX_WEIGHT)
    disturbance_tau_s: float = option(0.0, "disturbance observer's time constant, s (ours; 0 = "
                                      "off, the paper's MPC): the command becomes the MPC's "
                                      "minus the filtered gap between the measured and the "
                                      "commanded acceleration", lo=0.0, hi=60.0)
    wake_feedforward: bool = option(False, "predict the downwash each drone receives from the "
                                    "drones above it (the jet in closed form, "
                                    "bullet_swarm/method/wake_force.py, drifting with "
                                    "[wind] mean_mps) and cancel it in the command; a "
                                    "full-state controller takes it as an acceleration it "
                                    "turns into thrust, kept out of its set-point's path "
                                    "(ours; false: the paper's MPC)")


#: The ``wake`` method's forbidden regions (``avoidance.wake.region``): ``"rejectable"``, where
#: the predicted push exceeds what the lower drone's controller can reject, trailing the upper
#: drone and drifting with the wind; ``"support"``, the earlier region (the band at
#: ``force_fraction`` of the weight, the cone at the particles' support edge, in still air).
WAKE_REGIONS = ("rejectable", "support")
#: How the ``wake`` and ``orca3d`` methods resolve a head-on meeting (``avoidance.head_on``,
#: bullet_swarm/method/head_on.py): ``"priority"``, the lower index keeps its path and the
#: other yields sideways; ``"none"``, the rows alone (a symmetric standstill can hold).
HEAD_ON = ("priority", "none")
#: How far the ``wake`` method's cylinder r_i + r_j reaches in height
#: (``avoidance.wake.cylinder``): ``"band"``, over both drones' bands (the ORCA radii cover the
#: wake's edge for a loop that rejects nothing); ``"bodies"``, over the bodies' own clearance
#: |Δz| ≤ r_i + r_j, so that below it the region is the cone alone.
WAKE_CYLINDERS = ("band", "bodies")


@dataclasses.dataclass(frozen=True)
class WakeConfig(Section):
    """``[avoidance.wake]``: the ``wake`` method's own keys (docs/method.md §3.6); the other
    methods read none of them."""

    region: str = option("support", "the forbidden region: 'rejectable', the contour where "
                         "the predicted push on the lower drone exceeds what its controller "
                         "can reject, trailing the upper drone and drifting with the wind; "
                         "'support', the earlier band at force_fraction and cone at the "
                         "particles' 10-degree edge, in still air (the default: the rejectable "
                         "region lost height on crossing_16, docs/method.md §3.6)",
                         choices=WAKE_REGIONS)
    force_fraction: float = option(0.05, "region 'support': the band ends where the jet "
                                   "pushes the drone below with less than this fraction of "
                                   "its weight", lo=0.0, hi=1.0, lo_open=True)
    accepted_fraction: float = option(0.01, "region 'rejectable': the push a drone accepts "
                                      "without rejecting it, as a fraction of its weight (all "
                                      "the margin of the paper's loop without the observer); "
                                      "integral action adds u_max/g", lo=0.0, hi=1.0,
                                      lo_open=True)
    cylinder: str = option("band", "how deep the cylinder r_i + r_j reaches: 'band', over "
                           "the bands (the ORCA radii cover the wake's edge); 'bodies', over "
                           "the bodies' own clearance |dz| <= r_i + r_j, the cone alone below "
                           "it (for a loop that integrates)", choices=WAKE_CYLINDERS)
    share: float = option(0.75, "the share of the avoidance taken by the drone that would sit "
                          "in the other's wake (the lower one; level, the lighter); the other "
                          "takes the rest", lo=0.5, hi=1.0)


@dataclasses.dataclass(frozen=True)
class AvoidanceConfig(Section):
    """``[avoidance]``: the collision-avoidance method and its neighbours (docs/method.md §3)."""

    method: str = option("orca2d", "collision avoidance",
                         choices=registry_choices(registry.AVOIDANCE))
    tau_s: float = option(0.5, "ORCA time horizon τ, s (paper: 0.5)", lo=0.0, hi=60.0,
                          lo_open=True)
    neighbour_radius_m: float = option(2.0, "neighbours farther than this (horizontally for "
                                       "orca2d) are ignored, m", lo=0.0, lo_open=True)
    max_neighbours: int = option(7, "nearest neighbours considered per agent (the MPC's "
                                 "ORCA rows per horizon step)", lo=1, hi=64)
    right_hand_mps: float = option(0.0, "right-hand rule: lateral reference speed that breaks "
                                   "head-on deadlocks, m/s (ours; 0 = off, the paper's "
                                   "method)", lo=0.0, hi=10.0)
    right_hand_range_m: float = option(0.5, "right-hand rule acts on neighbours ahead closer "
                                       "than this, horizontally, m", lo=0.0, lo_open=True)
    head_on: str = option("none", "head-on meetings, for the 'wake' and 'orca3d' methods: "
                          "'priority', of two drones closing on each other within the "
                          "method's reach, the higher index yields sideways (its reference), "
                          "the lower keeps its path; 'none', the rows alone (a pair closing "
                          "head-on can stand still)", choices=HEAD_ON)
    yield_mps: float = option(0.15, "head_on 'priority': the yielding drone's sideways reference "
                              "speed until the pair's bodies clear each other horizontally, "
                              "fading to zero at the method's reach, m/s (above the field's "
                              "v_r, whose pull back onto the curve it must overcome)",
                              lo=0.0, hi=10.0)
    yield_depth_m: float = option(0.0, "head_on 'priority' with 'orca3d': how far apart in "
                                  "height a stack closing vertically, within r_i + r_j "
                                  "horizontally, starts its sidestep, m "
                                  "(0: twice r_i + r_j, the spheres' reach, as every other "
                                  "meeting)", lo=0.0, hi=10.0)
    wake: WakeConfig = field(default_factory=lambda: WakeConfig(), metadata={
        "doc": "the wake method's own keys ([avoidance.wake])"})


#: Keys that moved, by their old dotted name: a file or an override that still uses one gets
#: one line naming the new key (build).
MOVED_KEYS = {"avoidance.wake_force_fraction": "avoidance.wake.force_fraction",
              "avoidance.wake_share": "avoidance.wake.share",
              "avoidance.wake.head_on": "avoidance.head_on",
              "avoidance.wake.yield_mps": "avoidance.yield_mps"}


@dataclasses.dataclass(frozen=True)
class MetricsConfig(Section):
    """``[metrics]``: the yardsticks of a run's metrics that a scenario may set. Every avoidance
    method is measured against the same ones: no method's own key moves them."""

    wake_band_force_fraction: float = option(
        0.05, "the wake-band metric's threshold: a drone is in another's wake band where that "
        "drone's jet pushes it with at least this fraction of its weight (docs/method.md §8.7)",
        lo=0.0, hi=1.0, lo_open=True)


@dataclasses.dataclass(frozen=True)
class RewardConfig(Section):
    """``[reward]``: the weight of each reward term of the learning environments (the terms,
    in this order: bullet_swarm/sim/reward.py)."""

    progress: float = option(10.0, "paid per metre flown along the curve's tangent, 1/m",
                             lo=0.0, hi=1e9)
    path_error: float = option(10.0, "cost per metre of distance to the curve per second, "
                               "1/(m·s)", lo=0.0, hi=1e9)
    overlap: float = option(10.0, "cost per second of vertical overlap with another drone, "
                            "1/s", lo=0.0, hi=1e9)
    downwash: float = option(1000.0, "cost per N·s of downwash impulse received, 1/(N·s)",
                             lo=0.0, hi=1e12)
    effort: float = option(0.1, "cost per (m/s²)²·s of acceleration command, s³/m²", lo=0.0,
                           hi=1e9)
    collision: float = option(10.0, "cost per body touched at a tick's end, and per crash to "
                              "the ground", lo=0.0, hi=1e9)


@dataclasses.dataclass(frozen=True)
class VideoConfig(Section):
    """``[video]``: the off-screen MP4 of a run."""

    enabled: bool = option(True, "write an MP4 of the run")
    fps: int = option(30, "frames per simulated second", lo=1, hi=240)
    size: tuple[int, ...] = option((1280, 480), "[width, height] of the whole frame (two views "
                                   "side by side), pixels", lo=64, hi=8192, length=2)
    renderer: str = option("auto", "off-screen renderer", choices=RENDERERS)
    camera_target_m: tuple[float, ...] = option((), "perspective camera target [x, y, z], m; "
                                                "empty: framed automatically")
    camera_distance_m: float = option(0.0, "perspective camera distance, m; 0: automatic",
                                      lo=0.0)
    camera_yaw_deg: float = option(35.0, "perspective camera yaw, degrees")
    camera_pitch_deg: float = option(-25.0, "perspective camera pitch, degrees", lo=-89.0,
                                     hi=89.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.camera_target_m) not in (0, 3):
            raise ScenarioError(PYTHON_SOURCE, "camera_target_m", self.camera_target_m,
                                "must be empty or a list of 3 values [x, y, z]")
