"""The interaction force on a Crazyflie below another, measured from real flight logs.

Reads the on-board logs (Crazyflie micro-SD deck, binary) that Shi et al. published with
Neural-Swarm (ICRA 2020) and Neural-Swarm2 (T-RO 2021), and turns them into the measured
interaction force per vertical and horizontal offset bin. Our own code throughout (the logs'
repository states no licence): the binary layout, the firmware's quaternion compression and
the force formula are written from their descriptions; only the physical constants are taken
from the papers (below).

**The binary log.** Byte 0: the number k of logged variables; then k names ``name(c)``, each
followed by a comma, ``c`` a ``struct`` code of the value's type; a CRC-32 of the header
(4 bytes; the CRC of header + CRC is 0xffffffff). Then blocks: one byte, the number of
records r; r records of the k values (little-endian, packed); a CRC-32 of the block (count
byte + records). Units as logged: ``tick`` µs since logging began; ``stateEstimateZ.x/y/z``
mm, ``vx/vy/vz`` mm/s, ``ax/ay/az`` mm/s² (world frame, the specific force: +g on z in
hover); ``stateEstimateZ.quat``: the quaternion compressed into 32 bits (2 bits: the index of
the largest component, left out; then, from w down to x, 10 bits each for the other three:
sign bit, 9-bit magnitude of |q_i|·√2); ``pwm.m1_pwm`` … ``m4_pwm`` 0…65535; ``pm.vbatMV``
mV.

**The force** (Shi et al. 2020, eq. 2): F_a = m·a − f·R·e3, in newtons, world frame, with a the
logged acceleration including gravity (so m·a is the sum of all forces but gravity), R·e3
the body z axis from the quaternion and f the rotors' summed thrust from the PWM map
identified on a load cell, per motor in grams-force,

    f_i = c00 + c10·p + c01·v + c20·p² + c11·v·p,   p = pwm/65536,  v = V_bat/4.2 V

(:data:`CRAZYFLIE_THRUST_MAP_GF`, the Neural-Swarm2 coefficients of the "small"
Crazyflie 2.1, mass 32 g: :data:`CRAZYFLIE_MASS_KG`), and the motors' lag applied to it as a
first-order filter (time constant 57 ms: a factor 0.16 per 10 ms sample, the same papers).
F_a therefore holds every force on the drone that the static thrust map does not: drag, the
thrust lost in another drone's wake, and a bias of the map (≈ −0.01 N, drifting with the
battery), which the baseline removes.

**Processing** (:func:`flight_forces`, :func:`bin_forces`):

1. decode each drone's log; positions, accelerations and thrust onto one 100 Hz grid (linear
   interpolation), the drones' clocks aligned by the lag that best matches their set-points'
   motion (the swaps and walks start on one broadcast command; :func:`clock_lag_s`);
2. F_a per drone and sample, its z component (the lift loss acts along the body axis, which
   stays within a few degrees of vertical);
3. the **baseline**: per drone and flight, a straight line in time fitted to F_a,z over the
   samples where no other drone is above within :data:`CLEAR_XY_M` horizontally, subtracted
   (a flight with fewer than 10 such samples for a drone is left out for it);
4. **filters**: the lower drone at least :data:`MIN_HEIGHT_M` above the floor (no ground
   effect), |F_a,z| < :data:`MAX_ABS_FORCE_N` (log glitches), and, with three drones, only
   samples where the third is not above the lower one within :data:`CLEAR_XY_M` (one
   upper drone at a time);
5. **bins** of the offset of the upper drone (Δz = z_upper − z_lower, Δxy their horizontal
   distance): the mean F_a,z of the lower drone over the samples in each bin, and the
   number of samples and of flights behind it.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass
from pathlib import Path
from collections.abc import Iterable, Sequence

import numpy as np

#: Take-off mass of the "small" drones (Crazyflie 2.1 with motion-capture markers and the
#: micro-SD deck), Shi et al., Neural-Swarm2 (T-RO 2021).
CRAZYFLIE_MASS_KG = 0.032
#: Their PWM-and-battery to thrust map of one motor, grams-force: c00, c10, c01, c20, c11 in
#: f = c00 + c10·p + c01·v + c20·p² + c11·v·p, p = pwm/65536, v = V_bat/4.2 (same source).
CRAZYFLIE_THRUST_MAP_GF = (11.093358483549203, -39.08104165843915, -9.525647087583181,
                           20.573302305476638, 38.42885066644033)
#: The motors' lag as a first-order filter: factor per 10 ms sample (same source).
MOTOR_LAG_FACTOR = 0.16
GRID_HZ = 100.0
GRAVITY_MPS2 = 9.81
#: No other drone above the lower one within this horizontal distance: a baseline sample, and
#: the range within which a third drone excludes a sample. The measured push is zero (±3 mN)
#: from 0.15 m off the axis (docs/validation.md); in some swaps the drones never part by more
#: than ≈ 0.3 m, so a wider radius would leave those flights without a baseline.
CLEAR_XY_M = 0.2
MIN_HEIGHT_M = 0.3
MAX_ABS_FORCE_N = 0.49          # 50 g-force
#: Seconds dropped at each end of a log (take-off and landing transients).
EDGE_S = 1.0


class LogFormatError(ValueError):
    """A log file that is not in the micro-SD deck's format (names the file and the fault)."""


def decode(path: str | Path) -> dict[str, np.ndarray]:
    """The variables of one binary log, by name (without the type suffix), as float arrays.
    Blocks whose CRC fails are dropped (a torn write at power-off); a bad header raises
    :class:`LogFormatError`."""
    path = Path(path)
    raw = path.read_bytes()
    if not raw:
        raise LogFormatError(f"{path}: empty log")
    count, names, at = raw[0], [], 1
    for _ in range(count):
        comma = raw.find(b",", at)
        if comma < 0:
            raise LogFormatError(f"{path}: header ends inside the variable names")
        names.append(raw[at:comma].decode("ascii"))
        at = comma + 1
    if zlib.crc32(raw[:at + 4]) != 0xFFFFFFFF:
        raise LogFormatError(f"{path}: header CRC mismatch")
    try:
        fmt = struct.Struct("<" + "".join(name[-2] for name in names))
    except struct.error as err:
        raise LogFormatError(f"{path}: bad type code in {names}: {err}") from None
    at += 4
    records = []
    while at < len(raw):
        n = raw[at]
        end = at + 1 + n * fmt.size
        if end + 4 > len(raw):
            break                                       # torn last block
        if zlib.crc32(raw[at:end + 4]) == 0xFFFFFFFF:
            records.append(np.frombuffer(raw[at + 1:end], dtype=_dtype(fmt.format)))
        at = end + 4
    table = np.concatenate(records) if records else np.zeros(0, dtype=_dtype(fmt.format))
    return {name[:-3]: table[f"f{k}"].astype(float) for k, name in enumerate(names)}


def _dtype(fmt: str) -> np.dtype:
    return np.dtype([(f"f{k}", "<" + c) for k, c in enumerate(fmt.lstrip("<"))])


def decompress_quaternions(packed: np.ndarray) -> np.ndarray:
    """(n, 4) quaternions x, y, z, w from the firmware's 32-bit compressed form (see the module
    docstring): the three smaller components from 10 bits each, lowest bits first from w down
    to x, skipping the largest, which follows from the unit norm."""
    c = np.asarray(packed).astype(np.uint64)
    largest = (c >> np.uint64(30)).astype(np.int64)
    q = np.zeros((len(c), 4))
    shift = np.zeros(len(c), dtype=np.uint64)
    for i in (3, 2, 1, 0):
        field = (c >> shift) & np.uint64(0x3FF)
        value = (field & np.uint64(0x1FF)).astype(float) / 511.0 / np.sqrt(2.0)
        value = np.where(((field >> np.uint64(9)) & np.uint64(1)) == 1, -value, value)
        mine = largest != i
        q[mine, i] = value[mine]
        shift = shift + np.where(mine, 10, 0).astype(np.uint64)
    q[np.arange(len(c)), largest] = np.sqrt(np.maximum(0.0, 1.0 - (q * q).sum(axis=1)))
    return q


def thrust_N(pwm: np.ndarray, vbat_V: np.ndarray,
             coeffs: Sequence[float] = CRAZYFLIE_THRUST_MAP_GF) -> np.ndarray:
    """Summed static thrust (N) of the motors' PWM (n, 4), 0…65535, at battery voltage (n,)."""
    c00, c10, c01, c20, c11 = coeffs
    p = np.asarray(pwm, float) / 65536.0
    v = (np.asarray(vbat_V, float) / 4.2)[:, None]
    grams = c00 + c10 * p + c01 * v + c20 * p * p + c11 * v * p
    return grams.sum(axis=1) * GRAVITY_MPS2 / 1000.0


def motor_lag(thrust: np.ndarray, factor: float = MOTOR_LAG_FACTOR) -> np.ndarray:
    """The thrust through the motors' first-order lag on the 100 Hz grid:
    y[i+1] = (1 − factor)·y[i] + factor·x[i], y[0] = x[0]."""
    y = np.empty_like(thrust)
    y[0] = thrust[0]
    for i in range(len(thrust) - 1):
        y[i + 1] = (1.0 - factor) * y[i] + factor * thrust[i]
    return y


@dataclass(frozen=True)
class DroneTrack:
    """One drone's flight on the common grid: time (n,) s, position (n, 3) m, F_a (n, 3) N,
    and its body z axis (n, 3), world frame (the thrust's direction; None: not known)."""

    name: str
    t_s: np.ndarray
    pos_m: np.ndarray
    force_N: np.ndarray
    axis: np.ndarray | None = None


def drone_track(log: dict[str, np.ndarray], name: str, t_grid_s: np.ndarray,
                lag_s: float = 0.0, mass_kg: float = CRAZYFLIE_MASS_KG) -> DroneTrack:
    """F_a = m·a − f·R·e3 of one decoded log on ``t_grid_s`` (the log's own clock minus
    ``lag_s``)."""
    t = (log["tick"] - log["tick"][0]) * 1e-6 - lag_s
    est = "stateEstimateZ."

    def on_grid(x):
        return np.interp(t_grid_s, t, x)

    pos = np.column_stack([on_grid(log[est + k] / 1000.0) for k in "xyz"])
    acc = np.column_stack([on_grid(log[est + "a" + k] / 1000.0) for k in "xyz"])
    q = decompress_quaternions(log[est + "quat"])
    x, y, z, w = q.T
    axis = np.column_stack([2 * (x * z + y * w), 2 * (y * z - x * w), 1 - 2 * (x * x + y * y)])
    axis = np.column_stack([on_grid(axis[:, k]) for k in range(3)])
    pwm = np.column_stack([log[f"pwm.m{k}_pwm"] for k in (1, 2, 3, 4)])
    f = thrust_N(pwm, log["pm.vbatMV"] / 1000.0)
    f = motor_lag(on_grid(f))
    force = mass_kg * acc - f[:, None] * axis
    return DroneTrack(name, t_grid_s, pos, force, axis)


def clock_lag_s(logs: Sequence[dict[str, np.ndarray]], max_lag_s: float = 0.3) -> list[float]:
    """Each log's clock offset from the first one's (s): the lag that best matches the speed
    of its position set-point to the first log's (cross-correlation on a 1 ms grid)."""
    def setpoint_speed(log):
        t = (log["tick"] - log["tick"][0]) * 1e-6
        grid = np.arange(0.0, t[-1], 1e-3)
        xy = [np.interp(grid, t, log[f"ctrltargetZ.{k}"] / 1000.0) for k in "xyz"]
        speed = np.sqrt(sum(np.gradient(c, 1e-3) ** 2 for c in xy))
        return speed - speed.mean()

    ref = setpoint_speed(logs[0])
    lags = [0.0]
    span = int(max_lag_s * 1000)
    for log in logs[1:]:
        s = setpoint_speed(log)
        n = min(len(ref), len(s)) - 2 * span
        scores = [float(ref[span:span + n] @ s[span + k:span + k + n])
                  for k in range(-span, span + 1)]
        lags.append((int(np.argmax(scores)) - span) * 1e-3)
    return lags


def flight(paths: Sequence[str | Path], align: bool = True) -> list[DroneTrack]:
    """The drones of one flight (one log each, recorded together) on a common 100 Hz grid over
    the time all logs cover, less :data:`EDGE_S` at each end."""
    logs = [decode(p) for p in paths]
    lags = clock_lag_s(logs) if align and len(logs) > 1 else [0.0] * len(logs)
    ends = [(log["tick"][-1] - log["tick"][0]) * 1e-6 - lag for log, lag in zip(logs, lags)]
    starts = [-lag for lag in lags]
    t0, t1 = max(starts) + EDGE_S, min(ends) - EDGE_S
    grid = np.arange(t0, t1, 1.0 / GRID_HZ)
    return [drone_track(log, Path(p).name.split("_")[0], grid, lag)
            for log, p, lag in zip(logs, paths, lags)]


@dataclass(frozen=True)
class PairSamples:
    """Samples of a lower drone with one upper drone: offset of the upper drone, Δz (k,) and
    Δxy (k,) m, and the lower drone's baseline-free F_a,z (k,) N; from :func:`flight_forces`
    also where each sample is in its flight (k,) each: the lower and the upper drone's
    indices in the flight's tracks and the sample's index on their time grid (None
    otherwise)."""

    dz_m: np.ndarray
    dxy_m: np.ndarray
    force_z_N: np.ndarray
    lower: np.ndarray | None = None
    upper: np.ndarray | None = None
    sample: np.ndarray | None = None

    def with_forces(self, force_z_N: np.ndarray) -> PairSamples:
        """The same samples with another force (k,) N, e.g. a model's at each sample."""
        return PairSamples(self.dz_m, self.dxy_m, np.asarray(force_z_N, float), self.lower,
                           self.upper, self.sample)


def flight_forces(tracks: Sequence[DroneTrack]) -> PairSamples:
    """The baseline-free F_a,z of every drone against every other drone above it (processing
    steps 3-4 of the module docstring), all pairs of the flight together."""
    pos = np.stack([tr.pos_m for tr in tracks])                 # (d, n, 3)
    dz = pos[None, :, :, 2] - pos[:, None, :, 2]                # [lower, upper, sample]
    dxy = np.linalg.norm(pos[None, :, :, :2] - pos[:, None, :, :2], axis=-1)
    above = (dz > 0.0) & (dxy < CLEAR_XY_M)                     # upper over lower, in range
    out: tuple[list[np.ndarray], ...] = ([], [], [], [], [], [])
    for lo, tr in enumerate(tracks):
        fz = tr.force_N[:, 2]
        free = ~above[lo].any(axis=0)
        ok = (tr.pos_m[:, 2] >= MIN_HEIGHT_M) & (np.abs(fz) < MAX_ABS_FORCE_N)
        base = free & ok
        if base.sum() < 10:
            continue
        slope, intercept = np.polyfit(tr.t_s[base], fz[base], 1)
        fz = fz - (slope * tr.t_s + intercept)
        for up in range(len(tracks)):
            if up == lo:
                continue
            others = np.delete(above[lo], [up, lo], axis=0).any(axis=0)
            keep = ok & (dz[lo, up] > 0.0) & ~others
            out[0].append(dz[lo, up][keep])
            out[1].append(dxy[lo, up][keep])
            out[2].append(fz[keep])
            out[3].append(np.full(int(keep.sum()), lo))
            out[4].append(np.full(int(keep.sum()), up))
            out[5].append(np.flatnonzero(keep))
    dz_s, dxy_s, f_s, *where = (np.concatenate(x) if x else np.zeros(0) for x in out)
    return PairSamples(dz_s, dxy_s, f_s, *(w.astype(np.int64) for w in where))


def flights_in(folder: str | Path) -> list[list[Path]]:
    """The flights of a folder: its binary logs ``cfNN_KK`` grouped by the flight number KK."""
    by_flight: dict[str, list[Path]] = {}
    for path in sorted(Path(folder).iterdir()):
        name = path.name
        if name.startswith("cf") and "_" in name and "." not in name:
            by_flight.setdefault(name.split("_")[1], []).append(path)
    return [paths for _, paths in sorted(by_flight.items()) if len(paths) > 1]


@dataclass(frozen=True)
class Bins:
    """Mean F_a,z per (Δz, Δxy) bin: ``mean_N`` (nz, nxy) (NaN where empty), ``samples`` and
    ``flights`` (nz, nxy): how many 100 Hz samples and flights are behind each; ``per_flight_N``
    (f, nz, nxy): each flight's own bin means (NaN where it has none)."""

    dz_edges_m: np.ndarray
    dxy_edges_m: np.ndarray
    mean_N: np.ndarray
    samples: np.ndarray
    flights: np.ndarray
    per_flight_N: np.ndarray


def bin_forces(per_flight: Iterable[PairSamples], dz_edges_m: Sequence[float],
               dxy_edges_m: Sequence[float]) -> Bins:
    """Bin the samples of several flights (:func:`flight_forces`): all samples in a bin
    weigh alike in its mean."""
    dz_e, dxy_e = np.asarray(dz_edges_m, float), np.asarray(dxy_edges_m, float)
    shape = (len(dz_e) - 1, len(dxy_e) - 1)
    total, count, means = np.zeros(shape), np.zeros(shape), []
    for s in per_flight:
        iz = np.searchsorted(dz_e, s.dz_m, side="right") - 1
        ix = np.searchsorted(dxy_e, s.dxy_m, side="right") - 1
        inside = (iz >= 0) & (iz < shape[0]) & (ix >= 0) & (ix < shape[1])
        flat = iz[inside] * shape[1] + ix[inside]
        f_sum = np.bincount(flat, s.force_z_N[inside], shape[0] * shape[1]).reshape(shape)
        f_cnt = np.bincount(flat, None, shape[0] * shape[1]).reshape(shape)
        total += f_sum
        count += f_cnt
        with np.errstate(invalid="ignore", divide="ignore"):
            means.append(np.where(f_cnt > 0, f_sum / np.maximum(f_cnt, 1), np.nan))
    per_flight_N = np.array(means) if means else np.zeros((0, *shape))
    with np.errstate(invalid="ignore"):
        mean = np.where(count > 0, total / np.maximum(count, 1), np.nan)
    return Bins(dz_e, dxy_e, mean, count.astype(int),
                np.isfinite(per_flight_N).sum(axis=0), per_flight_N)

