"""bullet_swarm: downwash-aware multi-quadrotor navigation.

Distributed MPC (CasADi) following a time-varying vector field along a shared curve, with ORCA
collision-avoidance constraints on the horizontal velocity only (2D) or, as a baseline, on the
full 3D velocity; simulated in PyBullet, with the downwash as air particles.

The public API (see the README's "Python API" section)::

    import bullet_swarm as bs
    sc = bs.load("paper_motion_8")                       # a packaged name, or a .toml path
    sc = sc.with_overrides({"avoidance.method": "orca3d", "duration_s": 20.0})
    result = bs.simulate(sc)                            # in memory; out="dir" saves a run folder
    result.summary["vertical_overlap_time_s"], result.log["positions_m"].shape

A run is built and run in two steps where a caller needs them apart (an environment that steps
it, a test with parts of its own): :func:`build` turns a scenario into its parts,
:class:`Simulation` steps them one control tick at a time (``plan()``, ``tick(commands_mps2=,
residual_mps2=)``), and :class:`SwarmController` is the controllers alone, without the world
(``step(t_s, positions_m, velocities_mps) -> Plan``); ``simulate(parts)`` runs built parts.

Parts are chosen by name from registries (:mod:`bullet_swarm.registry`); register your own
with :func:`register_curve`, :func:`register_avoidance`, :func:`register_solver`,
:func:`register_model` and :func:`register_force`. Importing this package imports neither
PyBullet nor CasADi: the simulation's modules are imported by :func:`simulate`.
(``bullet_swarm.run`` is the command line, ``python -m bullet_swarm.run``.)
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path
from typing import TYPE_CHECKING
from collections.abc import Callable, Mapping

from bullet_swarm import registry
from bullet_swarm.config import (AgentsConfig, AvoidanceConfig, FieldConfig, MPCConfig,
                                 ScenarioError, VideoConfig)
from bullet_swarm.method.curves import Curve
from bullet_swarm.method.solvers import Solver
from bullet_swarm.physics.downwash.params import DownwashParams
from bullet_swarm.resources import scenario_names
from bullet_swarm.scenario import Scenario, from_dict

if TYPE_CHECKING:
    from bullet_swarm.sim.build import RunParts
    from bullet_swarm.sim.loop import SimResult

__version__ = "0.2.0"

__all__ = [
    "AgentsConfig", "AvoidanceConfig", "AvoidanceMethod", "AvoidanceRows", "Curve",
    "DownwashParams", "FieldConfig", "MPCConfig", "RunParts", "Scenario", "ScenarioError",
    "Simulation", "Solver", "SwarmController", "VideoConfig", "build", "downwash_probe",
    "from_dict", "load", "register_avoidance", "register_curve", "register_force",
    "register_model", "register_solver", "rerender", "scenario_names", "simulate",
]


def load(name_or_path: str | Path, overrides: Mapping | None = None) -> Scenario:
    """A validated scenario: a packaged one by name (:func:`scenario_names`) or a TOML file by
    path, with optional dotted-key ``overrides`` (validated; errors say they came from the
    API). Raises :class:`ScenarioError`."""
    from bullet_swarm import scenario
    sc = scenario.load(name_or_path)
    return sc.with_overrides(overrides) if overrides else sc


def simulate(sc: Scenario | RunParts | str | Path, *, out: str | Path | None = None,
        video: bool | None = None, progress: bool = False, plots: bool = True,
        threads: int | None = None, rerun: str | Path | None = None) -> SimResult:
    """Simulate a scenario (or the scenario named or at that path, or the parts of a run
    built by :func:`build`, which the run then owns) for its duration: the command line's
    run, as a function.

    Without ``out`` nothing is written: the result holds the summary (``result.summary``) and
    the per-tick log arrays (``result.log``). With ``out``, a run folder is written there
    (``scenario.json``, ``trajectory.npz``, ``summary.json``, plots, and the video unless
    ``video`` is False; an existing non-empty folder gets a ``-2`` sibling instead, as on the
    command line): ``result.out_dir``; it needs a scenario, not built parts (its observers
    watch the bodies as they are made). ``video`` None follows the scenario's
    ``video.enabled`` when saving; no video is drawn without ``out``. ``threads``: the MPC's
    solver threads (default: the spare cores). ``rerun``: also write a Rerun recording to
    this ``.rrd`` file (with ``out``; needs the viz extra, else
    :class:`~bullet_swarm.extras.MissingExtra`). ``plots``: the run folder's PNG plots, which
    need the plots extra: without it the rest is written, ``result.summary["plots_skipped"]``
    is the one line saying so and naming the pip command, and it is issued as a warning."""
    from bullet_swarm.sim.build import RunParts
    for key, value in (("out", out), ("rerun", rerun)):
        if value is not None and not isinstance(value, (str, os.PathLike)):
            raise TypeError(f"simulate({key}={value!r}): must be a path (str or pathlib.Path)")
    if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int)
                                or threads < 1):
        raise ValueError(f"simulate(threads={threads!r}): must be a whole number >= 1, or "
                         "None (the spare cores)")
    if isinstance(sc, RunParts):
        if out is not None or rerun is not None:
            raise ValueError("simulate(parts, out=...): a saved run is built from its "
                             "scenario; pass the scenario (parts.scenario)")
        from bullet_swarm.sim import loop
        return loop.simulate(sc, progress=progress)
    if not isinstance(sc, Scenario):
        sc = load(sc)
    if rerun is not None:
        if out is None:
            raise ValueError("rerun: a Rerun recording is written with a run folder: give out")
        from bullet_swarm import extras
        extras.require("viz", "a Rerun recording")
    if out is None:
        from bullet_swarm.sim import loop
        return loop.simulate(sc, progress=progress, threads=threads)
    if video is not None:
        sc = sc.with_overrides({"video.enabled": bool(video)})
    from bullet_swarm.output.folder import run_and_save
    from bullet_swarm.output.paths import new_run_outputs
    result = run_and_save(sc, new_run_outputs(Path(out), sc, rerun, flag="rerun"),
                          progress=progress, plots=plots, threads=threads, rerun=rerun)
    if result.summary.get("plots_skipped"):
        warnings.warn(result.summary["plots_skipped"], stacklevel=2)
    return result


def rerender(run_dir: str | Path, **options) -> Path:
    """Draw a saved run's video again from its ``replay.npz``, without simulating: a new MP4
    beside the run (its path is returned). Options as
    :func:`bullet_swarm.output.replay.rerender`: size, fps, start_s, end_s, views, renderer,
    out, jobs, progress."""
    from bullet_swarm.output import replay
    return replay.rerender(run_dir, **options)


def downwash_probe(offsets_m, *, upper="crazyflie21", lower="crazyflie21",
                   duration_s: float = 3.0, seed: int = 0, params=None, wind_mps=None):
    """Mean interaction force (k, 3) N, world frame, z up, on a lower drone held still and
    level, rotors at hover thrust, at each offset (dx, dy, dz) (k, 3) m from a hovering upper
    drone (dz < 0: below): the change of its aerodynamic force from free air, lift loss
    included, as flight logs measure it (docs/validation.md). ``upper``/``lower``: airframe
    names (``agents.airframe``); ``params``: DownwashParams (default: the defaults);
    ``wind_mps`` (3,): a steady wind the wake drifts with (default: still air). See
    :func:`bullet_swarm.validation.probe.downwash_probe`."""
    from bullet_swarm.validation.probe import downwash_probe as probe
    return probe(offsets_m, upper=upper, lower=lower, duration_s=duration_s, seed=seed,
                 params=params, wind_mps=wind_mps)


def register_curve(name: str, cls: type | None = None, *, replace: bool = False):
    """Register a curve kind (a frozen dataclass subclass of :class:`Curve`), usable as
    ``[curve] kind = "name"``; without ``cls``, a class decorator."""
    def add(c: type) -> type:
        if not (isinstance(c, type) and issubclass(c, Curve)):
            raise TypeError(f"a curve kind must be a subclass of bullet_swarm.Curve, got {c!r}")
        return registry.CURVES.register(name, c, replace=replace)
    return add if cls is None else add(cls)


def register_avoidance(name: str, method=None, *, replace: bool = False):
    """Register an avoidance method (an :class:`AvoidanceMethod` instance: ``dims`` and
    ``rows(...)``), usable as ``[avoidance] method = "name"``."""
    from bullet_swarm.method.avoidance import AvoidanceMethod

    def add(m):
        if isinstance(m, type):
            m = m()
        if not isinstance(m, AvoidanceMethod):
            raise TypeError("an avoidance method must be a bullet_swarm.AvoidanceMethod "
                            f"(dims and rows()), got {m!r}")
        if m.dims not in (0, 2, 3):
            raise ValueError(f"avoidance method {name!r}: dims must be 0, 2 or 3, "
                             f"got {m.dims!r}")
        return registry.AVOIDANCE.register(name, m, replace=replace)
    return add if method is None else add(method)


def register_solver(name: str, solver, *, replace: bool = False):
    """Register an MPC solver (a :class:`Solver`: a CasADi conic or nlpsol plugin and its
    options), usable as ``[mpc] solver = "name"``."""
    if not isinstance(solver, Solver):
        raise TypeError(f"a solver must be a bullet_swarm.Solver, got {solver!r}")
    return registry.SOLVERS.register(name, solver, replace=replace)


def register_model(name: str, factory: Callable, *, steps_physics: bool = True,
                   rotors: bool = False, capabilities=None, replace: bool = False):
    """Register a model: ``factory(world, scenario, colors) -> Fleet`` (the interface in
    :mod:`bullet_swarm.models.base`), usable as ``model = "name"``. ``steps_physics``: its
    fleet advances PyBullet at ``physics_hz``; ``capabilities``: what its fleets offer
    (:class:`~bullet_swarm.models.base.Capabilities`, which the scenario is checked against
    before a body exists: a run refuses a fleet that lacks one); ``rotors``: shorthand for
    ``Capabilities(rotors=...)`` when ``capabilities`` is not given."""
    from bullet_swarm.models.base import Capabilities, Model
    if not callable(factory):
        raise TypeError(f"a model factory must be callable, got {factory!r}")
    model = Model(factory, steps_physics, capabilities or Capabilities(rotors=rotors))
    return registry.MODELS.register(name, model, replace=replace)


#: Names that live with CasADi- or PyBullet-backed code, imported on first use.
_LAZY = {"AvoidanceMethod": "bullet_swarm.method.avoidance",
         "AvoidanceRows": "bullet_swarm.method.avoidance",
         "RunParts": "bullet_swarm.sim.build", "build": "bullet_swarm.sim.build",
         "Simulation": "bullet_swarm.sim.stepper",
         "SwarmController": "bullet_swarm.sim.controller"}


def register_force(name: str, kind=None, *, replace: bool = False):
    """Register a force source kind (a :class:`~bullet_swarm.models.base.ForceKind`
    instance, or a subclass, made with no arguments): every run asks it for a source
    (``make(world, fleet, scenario)``, called after the sources registered before it) and
    reports it through its hooks (log fields, summary, profile, points shown). Its
    ``section``, if any, becomes a scenario table ``[section]`` validated as its ``config``
    (a frozen dataclass subclass of :class:`bullet_swarm.config.Section`); it must be a name
    no scenario key or other source uses. Without ``kind``, a class decorator."""
    import dataclasses

    from bullet_swarm.config import Section
    from bullet_swarm.models.base import ForceKind
    from bullet_swarm.scenario import SECTIONS

    def add(k):
        if isinstance(k, type):
            k = k()
        if not isinstance(k, ForceKind):
            raise TypeError("a force source kind must be a bullet_swarm.models.base.ForceKind "
                            f"(make() and its hooks), got {k!r}")
        if k.section is not None:
            taken = {f.name for f in dataclasses.fields(Scenario)} | set(SECTIONS)
            others = {registry.FORCES.get(n).section for n in registry.FORCES if n != name}
            if not isinstance(k.section, str) or k.section in taken or k.section in others:
                raise ValueError(f"force source {name!r}: section {k.section!r} must be a new "
                                 "top-level name (not a scenario key or another source's "
                                 "section)")
            if not (isinstance(k.config, type) and issubclass(k.config, Section)
                    and dataclasses.is_dataclass(k.config)):
                raise TypeError(f"force source {name!r}: config must be a frozen dataclass "
                                f"subclass of bullet_swarm.config.Section, got {k.config!r}")
        return registry.FORCES.register(name, k, replace=replace)
    return add if kind is None else add(kind)


def __getattr__(name: str):
    if name in _LAZY:
        import importlib
        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'bullet_swarm' has no attribute {name!r}")
