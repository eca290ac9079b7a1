"""The downwash model as flown (bullet_swarm.validation.replay) against an independent account
of a moving source's wake.

Two drones fly together at a constant horizontal velocity v, one dz below the other, in still
air. The particles do not inherit the emitter's velocity, so the air reaching the lower drone's
rotors left the upper drone's a travel time τ(dz) earlier, from where it was then: the wake
trails by v·τ(dz), and the lower drone, which keeps up with its emitter, sits v·τ(dz) ahead of
it. τ follows from the jet's law written out here from the physics (momentum theory for the
emission speed u0 = 2·v_i, the round jet's decay constant for its core s_c, u = u0·s_c/s
beyond it). The model emits every ``emission_period_steps`` P from the pose at the period's
start, with birth times spread over it, so the wake also lags by v·δ, δ uniform on [0, P]
(params.py); and it tests the particles swept over a window W (``update_period_steps``) against
the drones' poses at its start, so a particle that crosses the lower rotors δ' into the window
meets the drone v·δ' behind where it then is, δ' uniform on [0, W]. The replayed force must
equal the held-still probe's averaged over the lateral offsets v·(τ(dz) + δ − δ') (measured
within 5 %: −19.5 to −20.8 against −20.3 mN). Held still with no offset (the comparison the
bench made before the flights were replayed: −54 mN) and twice the travel time (a wake half
as fast: −1.7 mN) must both fail it; at v = 0 the replay is the held-still probe.

An upper drone tilted by θ (the logged attitude, replayed) sheds its jets along its axis: at
depth dz they are centred dz·tan θ aside, so a drone right below it feels what a drone that
far aside of a level one does; level, it would feel the axis's push (which must fail).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import bullet_swarm
from bullet_swarm.models.quadrotor.params import CrazyflieParams
from bullet_swarm.physics.downwash.params import DownwashParams
from bullet_swarm.validation.flightlogs import DroneTrack
from bullet_swarm.rotations import quat_to_rotmat, tilt_rad
from bullet_swarm.validation.replay import replay_forces, tilt_quaternion, track_at

FRAME = dataclasses.replace(CrazyflieParams(), name="crazyflie21_32g", mass_kg=0.032)
DZ_M = 0.5
SPEED_MPS = 1.5
HEIGHT_M = 3.0
DURATION_S = 2.6
SKIP_S = 0.4          # the trail builds up over τ once the pair starts (held before it)
#: Shot noise of a 2 s mean at these offsets: measured 2-4 % between seeds; both sides noisy.
TOLERANCE = 0.12


def travel_time_s(depth_m: float) -> float:
    """The age at which the upper drone's air reaches ``depth_m`` below it, written out from
    the jet's law (params.py's sources) without the model's code."""
    rho = DownwashParams().air_density_kgpm3
    thrust = FRAME.mass_kg * 9.81                           # hover
    v_i = math.sqrt(thrust / 4 / (2 * rho * math.pi * FRAME.prop_radius_m ** 2))
    u0 = 2.0 * v_i
    core = 5.8 * math.sqrt(4 * thrust / (math.pi * rho)) / u0
    if depth_m <= core:
        return depth_m / u0
    # s·ds/dt = u0·s_c beyond the core: t = s_c/u0 + (s² − s_c²)/(2·u0·s_c)
    return core / u0 + (depth_m ** 2 - core ** 2) / (2 * u0 * core)


TILT_DEG = 10.0


def pair(speed_mps: float, tilt_deg: float = 0.0) -> list[DroneTrack]:
    """Two drones dz apart flying at ``speed_mps`` along x, the upper tilted about y."""
    t = np.arange(1.0, 1.0 + DURATION_S, 0.01)
    x = speed_mps * (t - t[0])
    up = np.column_stack([x, np.zeros_like(t), np.full_like(t, HEIGHT_M)])
    low = up - [0.0, 0.0, DZ_M]
    tilt = math.radians(tilt_deg)
    axis = np.tile([math.sin(tilt), 0.0, math.cos(tilt)], (len(t), 1))
    return [DroneTrack("upper", t, up, np.zeros_like(up), axis),
            DroneTrack("lower", t, low, np.zeros_like(low))]


@pytest.fixture(scope="module")
def forces():
    """Mean vertical force on the lower drone: replayed at rest and moving, and held still at
    no offset, at v·τ and at 2·v·τ aside."""
    flights = [pair(0.0), pair(SPEED_MPS), pair(0.0, TILT_DEG)]
    replayed = replay_forces(flights, airframe=FRAME)
    t = flights[0][0].t_s
    later = t >= t[0] + SKIP_S
    d = DownwashParams()
    emit_s = d.emission_period_steps / 240.0 * (np.arange(3) + 0.5) / 3
    window_s = d.update_period_steps / 240.0 * (np.arange(2) + 0.5) / 2
    lag_s = (emit_s[:, None] - window_s[None, :]).ravel()         # δ − δ', 6 points
    tau = travel_time_s(DZ_M)
    trail, twice = SPEED_MPS * (tau + lag_s), SPEED_MPS * (2 * tau + lag_s)
    aside = DZ_M * math.tan(math.radians(TILT_DEG))
    offsets = [[0.0, 0.0, -DZ_M]] + [[x, 0.0, -DZ_M] for x in (*trail, *twice, aside)]
    held = bullet_swarm.downwash_probe(offsets, upper=FRAME, lower=FRAME,
                                       duration_s=DURATION_S - SKIP_S)[:, 2]
    k = len(lag_s)
    return {"rest": replayed[0][1, later, 2].mean(), "moving": replayed[1][1, later, 2].mean(),
            "held": held[0], "held_trail": held[1:1 + k].mean(),
            "held_twice": held[1 + k:-1].mean(), "trail_m": trail.mean(),
            "tilted": replayed[2][1, later, 2].mean(), "held_aside": held[-1]}


def test_the_trail_is_what_the_test_resolves(forces):
    # 8.9 cm at 1.5 m/s and 0.5 m (10.2 with the discretisation's lags): comparable with the
    # wake's width there, so it matters
    assert 0.06 < SPEED_MPS * travel_time_s(DZ_M) < 0.12
    assert 0.08 < forces["trail_m"] < 0.12


def test_replayed_at_rest_is_the_held_probe(forces):
    assert forces["rest"] == pytest.approx(forces["held"], rel=TOLERANCE)


def test_a_moving_pair_feels_the_wake_trailing_by_its_travel_time(forces):
    assert forces["moving"] == pytest.approx(forces["held_trail"], rel=TOLERANCE), forces
    # the baselines that must fail: the wake straight below (held still), or trailing twice
    # as far (half the travel speed)
    assert forces["moving"] != pytest.approx(forces["held"], rel=TOLERANCE), forces
    assert forces["moving"] != pytest.approx(forces["held_twice"], rel=TOLERANCE), forces


def test_a_tilted_drone_sheds_its_wake_along_its_axis(forces):
    assert forces["tilted"] == pytest.approx(forces["held_aside"], rel=TOLERANCE), forces
    assert forces["tilted"] != pytest.approx(forces["held"], rel=TOLERANCE), forces


def test_tilt_quaternion_takes_the_vertical_to_the_axis():
    axis = np.array([[0.0, 0.0, 1.0], [math.sin(0.3), 0.0, math.cos(0.3)], [0.1, -0.2, 0.97]])
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    rot = quat_to_rotmat(tilt_quaternion(axis))
    assert rot[:, :, 2] == pytest.approx(axis)
    assert tilt_rad(rot) == pytest.approx(np.arccos(axis[:, 2]))


def test_a_track_is_held_at_its_ends():
    tr = pair(SPEED_MPS)[0]
    pos, vel, axis = track_at(tr, np.array([0.0, tr.t_s[0], 2.0, tr.t_s[-1] + 1.0]))
    assert np.all(axis == [0.0, 0.0, 1.0])                 # level unless asked
    assert pos[0] == pytest.approx(tr.pos_m[0]) and np.all(vel[0] == 0.0)
    assert pos[2, 0] == pytest.approx(SPEED_MPS * (2.0 - tr.t_s[0]))
    assert vel[2, 0] == pytest.approx(SPEED_MPS)
    assert pos[3] == pytest.approx(tr.pos_m[-1]) and np.all(vel[3] == 0.0)


def test_bad_flights_are_refused():
    a, b = pair(0.0)
    with pytest.raises(ValueError, match="one time grid"):
        replay_forces([[a, dataclasses.replace(b, t_s=b.t_s + 0.005)]], airframe=FRAME)
    with pytest.raises(ValueError, match="at least one"):
        replay_forces([], airframe=FRAME)
