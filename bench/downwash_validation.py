"""Benchmark: the downwash model against the interaction force measured on real Crazyflies.

The flights are the Neural-Swarm / Neural-Swarm2 data collections (Shi et al., ICRA 2020;
T-RO 2021), github aerorobotics/neural-swarm, folder data/training: pass the path of a
checkout with ``--logs`` (nothing of it is copied here; the repository states no licence).
Only the folders with Crazyflies alone ("small" drones) are read:

* calibration: datacollection21_06_16_2020/swap_ss (two drones swapping above each other);
* held out, never seen by the fit: the three-drone swaps of the same day (swap_sss), its
  random walks (randomwalk_ss, randomwalk_sss), and the 2019 collections
  (datacollection19_12_11_2019 swap_small_small, random_walk_small_small;
  datacollection20_12_20_2019 swap_sss, random_walk_sss).

The logs are processed by bullet_swarm.validation.flightlogs (formula, constants, baseline,
filters: its docstring). The model is :func:`bullet_swarm.validation.probe.downwash_probe` on a
grid of offsets (the flights' drones: a Crazyflie 2.1 of 32 g, so the hover thrust is theirs),
interpolated to every logged sample's offset and binned exactly as the measurement: the bins
compare like with like whatever the distribution of samples inside a bin.

The rotor model's force is linear in its gain κ (params.rotor_inflow_gain): F = F(κ=0) +
κ·(F(κ=1) − F(κ=0)) exactly, with the same seed (the drones are held, so the particles and
their hits do not depend on the forces). ``--fit`` fits κ on the calibration bins (relative
least squares over the bins within 15 cm of the axis, Δz 0.2–0.45 m, bins of ≥ 20 samples) and
its spread over the calibration flights (one fit per flight); ``--scan`` also scans the jet's
spreading rate S (B kept at 5.8 or tied to S by the jet's momentum flux) and keeps the best; without
``--fit`` the defaults (params.py) are evaluated. ``--speed-profile`` does all of it with the
particles at the self-similar jet's speed at their angle (params.speed_profile).

The model as flown (bullet_swarm.validation.replay): every flight replayed, its drones moved
along their logged tracks, level or tilted as logged, the particle system's force on the lower
drone at each of its samples, binned as the measurement (``--flown-seeds`` seeds of each; 0
skips it). It uses the evaluated κ and S: nothing is refitted on it. ``--fit-flown`` fits κ
on the calibration group as flown instead (tilted as logged: the replayed force is linear in
κ too, so two replays per jet give every κ), for S or, with ``--scan``, each jet of the scan,
prints every group's ratios against the goals' bands, and stops.

Prints the tables of docs/validation.md and writes its two figures.

    .venv/bin/python bench/downwash_validation.py --logs /path/to/neural-swarm [--fit [--scan]]

Also writes the calibration points tests/test_downwash_calibration.py checks
(tests/data/downwash_calibration.json: measured bins of the calibration group, the offsets
of their samples, the fit's spread) with ``--write-calibration``.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import warnings
from pathlib import Path

import numpy as np

from bullet_swarm import extras
from bullet_swarm.models.quadrotor.params import CrazyflieParams
from bullet_swarm.physics.downwash.params import DownwashParams
from bullet_swarm.validation import flightlogs as fl
from bullet_swarm.validation.probe import downwash_probe
from bullet_swarm.validation.replay import replay_forces

ROOT = Path(__file__).resolve().parents[1]
CALIBRATION = {"calibration: swap_ss 2020-06-16": ["datacollection21_06_16_2020/swap_ss"]}
HELD_OUT = {
    "3-drone swaps 2020-06-16": ["datacollection21_06_16_2020/swap_sss"],
    "random walks 2020-06-16": ["datacollection21_06_16_2020/randomwalk_ss",
                                "datacollection21_06_16_2020/randomwalk_sss"],
    "2019 collections": ["datacollection19_12_11_2019/swap_small_small",
                         "datacollection19_12_11_2019/random_walk_small_small",
                         "datacollection20_12_20_2019/swap_sss",
                         "datacollection20_12_20_2019/random_walk_sss"],
}
DZ_EDGES = np.round(np.arange(0.15, 0.851, 0.05), 3)
DXY_EDGES = np.array([0.0, 0.05, 0.10, 0.15, 0.25])
DXY_FINE = np.round(np.arange(0.0, 0.2001, 0.025), 3)
#: The model's grid (m): interpolated bilinearly to each sample.
GRID_DZ = np.round(np.arange(0.15, 0.851, 0.05), 3)
GRID_DXY = np.round(np.arange(0.0, 0.3501, 0.025), 3)
FIT_DZ = (0.2, 0.45)
MIN_SAMPLES = 20
#: The flights' drones: Crazyflie 2.1 with markers and the micro-SD deck (flightlogs.py).
FLIGHT_AIRFRAME = dataclasses.replace(CrazyflieParams(), name="crazyflie21_32g",
                                      mass_kg=fl.CRAZYFLIE_MASS_KG)


def bin_cells(i: int, j: int) -> str:
    """The table cells of bin (Δz i, Δxy j): its two ranges, m."""
    return (f"{DZ_EDGES[i]:.2f}–{DZ_EDGES[i + 1]:.2f} | "
            f"{DXY_EDGES[j]:.2f}–{DXY_EDGES[j + 1]:.2f}")


def spread_cell(lo: np.ndarray, hi: np.ndarray, i: int, j: int) -> str:
    """The cell of a bin's spread over the folders, N ("–" where it has none)."""
    return f"{lo[i, j]:+.3f} … {hi[i, j]:+.3f}" if np.isfinite(lo[i, j]) else "–"


def model_grid(params: DownwashParams, sim_s: float, seed: int = 0) -> np.ndarray:
    """The probe's downward interaction force (N, negative: down) on GRID_DZ × GRID_DXY."""
    off = np.array([[dxy, 0.0, -dz] for dz in GRID_DZ for dxy in GRID_DXY])
    params = params.holding_wakes(2 * len(off), margin=3.0)
    f = downwash_probe(off, upper=FLIGHT_AIRFRAME, lower=FLIGHT_AIRFRAME, duration_s=sim_s,
                       seed=seed, params=params)
    return f[:, 2].reshape(len(GRID_DZ), len(GRID_DXY))


def at_samples(grid: np.ndarray, s: fl.PairSamples) -> np.ndarray:
    """The model grid interpolated to each sample's (Δz, Δxy) (0 beyond the grid's Δxy)."""
    from scipy.interpolate import RegularGridInterpolator
    f = RegularGridInterpolator((GRID_DZ, GRID_DXY), grid, bounds_error=False, fill_value=0.0)
    dz = np.clip(s.dz_m, GRID_DZ[0], GRID_DZ[-1])
    return f(np.column_stack([dz, s.dxy_m]))


def modelled(samples: list[fl.PairSamples], grid: np.ndarray) -> list[fl.PairSamples]:
    """The samples with the model's force in place of the measured one."""
    return [fl.PairSamples(s.dz_m, s.dxy_m, at_samples(grid, s)) for s in samples]


def jet(params: DownwashParams, spreading: float, tied: bool) -> DownwashParams:
    """``params`` with the spreading rate S and the scattering cone at 3.1 standard deviations
    of the spread, as in the defaults; ``tied``: the decay constant B = (B·S)/S of the same
    momentum flux (B·S = 5.8·0.094 for the round jet of Hussein et al. 1994: the self-similar
    jet's momentum conservation ties the centre-line decay to the width), else B = 5.8."""
    sigma = spreading / (2.0 * np.sqrt(np.log(2.0)))
    return dataclasses.replace(params, jet_spreading_rate=spreading,
                               jet_decay_constant=JET_BS / spreading if tied else 5.8,
                               scatter_half_angle_deg=float(np.degrees(np.arctan(3.1 * sigma))))


#: B·S of the round jet (Hussein, Capp & George 1994: B = 5.8, S = 0.094).
JET_BS = 5.8 * 0.094
#: (S, B tied to S) pairs of ``--scan``.
SPREADING_SCAN = ((0.094, False), (0.13, True), (0.13, False), (0.16, False), (0.19, True),
                  (0.19, False))


#: Floor of the fit's error scale (N): the bins' noise (bins with no drone above scatter by
#: ±5–10 mN), so that bins near zero do not dominate a relative fit.
FIT_FLOOR_N = 0.01


def fit_weights(meas: fl.Bins) -> np.ndarray:
    use = fit_mask(meas)
    return np.where(use, 1.0 / (np.abs(np.nan_to_num(meas.mean_N)) + FIT_FLOOR_N), 0.0)


def fit_gain(meas: fl.Bins, zero: fl.Bins, one: fl.Bins) -> float:
    """κ minimising Σ ((F0 + κ·(F1 − F0) − F_meas) / (|F_meas| + floor))² over the fit
    bins: a relative fit that noise near zero cannot steer."""
    w = fit_weights(meas)
    use = w > 0
    a = ((one.mean_N - zero.mean_N) * w)[use]
    r = ((meas.mean_N - zero.mean_N) * w)[use]
    return float(a @ r / (a @ a))


def fit_mask(meas: fl.Bins) -> np.ndarray:
    centre = 0.5 * (meas.dz_edges_m[:-1] + meas.dz_edges_m[1:])
    rows = (centre > FIT_DZ[0]) & (centre < FIT_DZ[1])
    cols = meas.dxy_edges_m[:-1] < 0.15 - 1e-9
    return rows[:, None] & cols[None, :] & (meas.samples >= MIN_SAMPLES) & np.isfinite(meas.mean_N)


#: Calibration bins the test checks the probe against: (Δz bin index, Δxy bin index).
TEST_BINS = ((2, 0), (4, 0), (2, 1))
CALIBRATION_FILE = ROOT / "tests" / "data" / "downwash_calibration.json"
#: The same for the particles at the jet's speed profile (``--speed-profile``), with its S.
PROFILE_CALIBRATION_FILE = ROOT / "tests" / "data" / "downwash_calibration_profile.json"


def write_calibration(cal: list[fl.PairSamples], cal_bins: fl.Bins, kappa: float,
                      sd: float, params: DownwashParams | None = None) -> None:
    """The measured calibration bins of TEST_BINS with the offsets of their samples (Δz median,
    Δxy quantiles), for tests/test_downwash_calibration.py."""
    import json
    dz = np.concatenate([s.dz_m for s in cal])
    dxy = np.concatenate([s.dxy_m for s in cal])
    points = []
    for i, j in TEST_BINS:
        inside = ((dz >= DZ_EDGES[i]) & (dz < DZ_EDGES[i + 1]) & (dxy >= DXY_EDGES[j])
                  & (dxy < DXY_EDGES[j + 1]))
        points.append({"dz_m": [float(DZ_EDGES[i]), float(DZ_EDGES[i + 1])],
                       "dxy_m": [float(DXY_EDGES[j]), float(DXY_EDGES[j + 1])],
                       "measured_N": round(float(cal_bins.mean_N[i, j]), 5),
                       "samples": int(cal_bins.samples[i, j]),
                       "flights": int(cal_bins.flights[i, j]),
                       "dz_median_m": round(float(np.median(dz[inside])), 4),
                       "dxy_quantiles_m": [round(float(q), 4) for q in
                                           np.quantile(dxy[inside], [0.1, 0.3, 0.5, 0.7, 0.9])]})
    profile = params is not None and params.speed_profile
    path = PROFILE_CALIBRATION_FILE if profile else CALIBRATION_FILE
    jet_fields = ({"speed_profile": True, "jet_spreading_rate": params.jet_spreading_rate,
                   "scatter_half_angle_deg": round(params.scatter_half_angle_deg, 3),
                   "jet_decay_constant": params.jet_decay_constant} if profile else {})
    path.write_text(json.dumps({
        "source": "bench/downwash_validation.py --fit --write-calibration"
                  + (" --speed-profile" if profile else "") + ": Neural-Swarm flights "
                  "(Shi et al. 2020, 2021), datacollection21_06_16_2020/swap_ss, processed by "
                  "bullet_swarm.validation.flightlogs",
        **jet_fields,
        "rotor_inflow_gain": round(kappa, 4), "gain_sd_over_flights": round(sd, 4),
        "bins": points}, indent=1) + "\n")
    print(f"wrote {path}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--logs", type=Path, required=True,
                        help="checkout of github aerorobotics/neural-swarm")
    parser.add_argument("--sim-s", type=float, default=3.0)
    parser.add_argument("--fit", action="store_true", help="fit κ on the calibration group")
    parser.add_argument("--scan", action="store_true",
                        help="with --fit: also scan the jet's spreading rate S")
    parser.add_argument("--speed-profile", action="store_true",
                        help="the particles at the self-similar jet's speed at their angle "
                             "(downwash.speed_profile), fitted and evaluated so")
    parser.add_argument("--spreading", type=float, default=None,
                        help="the jet's spreading rate S to fit or evaluate (cone at 3.1 σ, "
                             "B = 5.8); default: params.py's")
    parser.add_argument("--flown-seeds", type=int, default=2,
                        help="seeds of the model as flown (the flights replayed), averaged; "
                             "0: skip it")
    parser.add_argument("--fit-flown", action="store_true",
                        help="fit κ on the calibration group as flown (tilted as logged, "
                             "--flown-seeds seeds) for S (with --scan: each S of the scan), "
                             "judge every group against the goals, and stop")
    parser.add_argument("--out", type=Path, default=ROOT / "docs")
    parser.add_argument("--write-calibration", action="store_true",
                        help="write tests/data/downwash_calibration.json")
    args = parser.parse_args()
    extras.require_or_exit("plots", "bench/downwash_validation.py (its figures)")
    training = args.logs / "data" / "training"
    if not training.is_dir():
        sys.exit(f"--logs {args.logs}: no data/training folder (a checkout of "
                 "aerorobotics/neural-swarm is expected)")

    groups = {**CALIBRATION, **HELD_OUT}
    folder_tracks = {f: [fl.flight(paths, align=False) for paths in fl.flights_in(training / f)]
                     for fs in groups.values() for f in fs}
    folder_samples = {f: [fl.flight_forces(t) for t in tracks]
                      for f, tracks in folder_tracks.items()}
    lags = [l * 1e3 for f in folder_samples if "swap" in f
            for paths in fl.flights_in(training / f)
            for l in fl.clock_lag_s([fl.decode(p) for p in paths])[1:]]
    print(f"set-point clock lag between drones in the swaps (not applied): median "
          f"{np.median(lags):+.0f} ms, |lag| 90th percentile {np.percentile(np.abs(lags), 90):.0f} "
          f"ms over {len(lags)} drone pairs")

    def bins(samples):
        return fl.bin_forces(samples, DZ_EDGES, DXY_EDGES)

    def gain_grids(params):
        return {"zero": model_grid(dataclasses.replace(params, rotor_inflow_gain=0.0),
                                   args.sim_s),
                "one": model_grid(dataclasses.replace(params, rotor_inflow_gain=1.0),
                                  args.sim_s)}

    cal = folder_samples[CALIBRATION["calibration: swap_ss 2020-06-16"][0]]
    cal_bins = bins(cal)
    use = fit_mask(cal_bins)

    def fitted(g):
        kappa = fit_gain(cal_bins, bins(modelled(cal, g["zero"])), bins(modelled(cal, g["one"])))
        mod = bins(modelled(cal, g["zero"] + kappa * (g["one"] - g["zero"])))
        w = fit_weights(cal_bins)
        rms = float(np.sqrt(np.mean(((mod.mean_N - cal_bins.mean_N) * w)[use] ** 2)))
        return kappa, rms

    base = DownwashParams(speed_profile=args.speed_profile)
    if args.spreading is not None:
        base = jet(base, args.spreading, tied=False)
    if args.fit_flown:
        scan = ([jet(base, sp, tied) for sp, tied in SPREADING_SCAN] if args.scan else [base])
        fit_flown(groups, folder_tracks, folder_samples, scan, max(1, args.flown_seeds))
        return
    if args.fit and args.scan:
        print(f"\nfit on the calibration group ({use.sum()} bins): spreading rate S scanned "
              "(B = 5.8 or (B·S)/S, cone at 3.1 σ), κ by least squares for each")
        print("| S | B | κ | rms of (model − measured)/(|measured| + 10 mN) |\n|---:|---:|---:|---:|")
        best = None
        for spreading, tied in SPREADING_SCAN:
            params = jet(base, spreading, tied)
            g = gain_grids(params)
            kappa, rms = fitted(g)
            print(f"| {spreading:.3f} | {params.jet_decay_constant:.2f} | {kappa:.3f} | {rms:.3f} |")
            if best is None or rms < best[0]:
                best = (rms, params, g)
        _, base, grids = best
    else:
        grids = gain_grids(base)
    kappa, rms = fitted(grids)
    per_flight = [fit_gain(bins([s]), bins(modelled([s], grids["zero"])),
                           bins(modelled([s], grids["one"])))
                  for s in cal if fit_mask(bins([s])).any()]
    sd = np.std(per_flight, ddof=1)
    print(f"\nS = {base.jet_spreading_rate:.3f}, B = {base.jet_decay_constant:.3f}, cone "
          f"{base.scatter_half_angle_deg:.1f}°: κ = {kappa:.3f} (rms weighted error {rms:.3f}); "
          f"fitted per calibration flight ({len(per_flight)}): mean {np.mean(per_flight):.3f}, "
          f"sd {sd:.3f} ({sd / kappa:.0%}), range {min(per_flight):.3f}–{max(per_flight):.3f}, "
          f"standard error {sd / np.sqrt(len(per_flight)):.3f}")
    if not args.fit:
        print(f"(rotor_inflow_gain = {base.rotor_inflow_gain:.3f}, used below)")
        kappa = base.rotor_inflow_gain
    if args.write_calibration:
        write_calibration(cal, cal_bins, kappa, sd, base)
    grids["plate"] = model_grid(dataclasses.replace(DownwashParams(), rotor_model=False,
                                                    jet_spreading_rate=0.094,
                                                    jet_decay_constant=5.8,
                                                    scatter_half_angle_deg=10.0), args.sim_s)
    grid = grids["zero"] + kappa * (grids["one"] - grids["zero"])
    flown = ({attitude: as_flown(folder_tracks, folder_samples,
                                 dataclasses.replace(base, rotor_inflow_gain=kappa),
                                 args.flown_seeds, attitude)
              for attitude in (False, True)} if args.flown_seeds > 0 else None)

    folder_bins = {f: bins(s) for f, s in folder_samples.items()}
    stacked = np.stack([np.where(b.samples >= MIN_SAMPLES, b.mean_N, np.nan)
                        for b in folder_bins.values()])
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # bins no folder fills
        lo, hi = np.nanmin(stacked, axis=0), np.nanmax(stacked, axis=0)
    results = {}
    for name, folders in groups.items():
        samples = [s for f in folders for s in folder_samples[f]]
        meas, mod, plate = (bins(samples), bins(modelled(samples, grid)),
                            bins(modelled(samples, grids["plate"])))
        results[name] = (meas, mod)
        print(f"\n### {name} ({len(samples)} flights)\n")
        print("| Δz (m) | Δxy (m) | samples (flights) | measured (N) | spread over folders (N) "
              "| model (N) | model / measured | earlier model (N) |")
        print("|---|---|---:|---:|---:|---:|---:|---:|")
        for i in range(len(DZ_EDGES) - 1):
            for j in range(len(DXY_EDGES) - 1):
                if meas.samples[i, j] < MIN_SAMPLES:
                    continue
                m, g = meas.mean_N[i, j], mod.mean_N[i, j]
                print(f"| {bin_cells(i, j)} | {meas.samples[i, j]} ({meas.flights[i, j]}) "
                      f"| {m:+.4f} | {spread_cell(lo, hi, i, j)} | {g:+.4f} | {g / m:.2f} | "
                      f"{plate.mean_N[i, j]:+.4f} |")
    print("\nmodel grid (N, downward force negative), rows Δz, columns Δxy:")
    print("| Δz \\ Δxy | " + " | ".join(f"{x:.3f}" for x in GRID_DXY) + " |")
    print("|---|" + "---:|" * len(GRID_DXY))
    for i, z in enumerate(GRID_DZ):
        print(f"| {z:.2f} | " + " | ".join(f"{v:+.4f}" for v in grid[i]) + " |")
    tilted = (print_as_flown(groups, folder_tracks, folder_samples, flown, grid, lo, hi, base)
              if flown is not None else {})
    plot(results, folder_samples, groups, grid, grids["plate"], args.out, tilted)


#: The goals' bands of model / measured (docs/validation.md, "Goals"): on the axis over Δz
#: 0.2–0.6 m, ±30 %; 5–10 cm off it, ±40 %, at every depth binned.
ON_AXIS_BAND, OFF_AXIS_BAND, ON_AXIS_DZ = (0.7, 1.3), (0.6, 1.4), (0.2, 0.6)


def goal_ratios(meas: fl.Bins, mod: fl.Bins) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                       np.ndarray]:
    """(Δz centres, ratios) on the axis within ON_AXIS_DZ and (Δz centres, ratios) 5–10 cm
    off it, over the bins of at least MIN_SAMPLES measured samples."""
    centre = 0.5 * (meas.dz_edges_m[:-1] + meas.dz_edges_m[1:])
    full = meas.samples >= MIN_SAMPLES
    on = full[:, 0] & (centre > ON_AXIS_DZ[0]) & (centre < ON_AXIS_DZ[1])
    off = full[:, 1]
    ratio = mod.mean_N / meas.mean_N
    return centre[on], ratio[on, 0], centre[off], ratio[off, 1]


def fit_flown(groups: dict[str, list[str]], folder_tracks, folder_samples,
              scan: list[DownwashParams], seeds: int) -> None:
    """For each jet of ``scan``: the flights replayed tilted as logged with κ = 0 and κ = 1
    (the force is linear in κ, the tracks being imposed), κ fitted on the calibration bins as
    flown (:func:`fit_gain`), and every group's ratios against the goals' bands."""
    def mean_over_seeds(flown, f):
        return [s.with_forces(np.mean([flown[f][k][i].force_z_N for k in range(seeds)], axis=0))
                for i, s in enumerate(folder_samples[f])]

    cal_name = next(iter(CALIBRATION))
    print(f"\nκ fitted as flown (tilted as logged, {seeds} seed(s)); ratio = model / measured; "
          f"goals: on the axis {ON_AXIS_DZ[0]}–{ON_AXIS_DZ[1]} m within "
          f"{ON_AXIS_BAND[0]}–{ON_AXIS_BAND[1]}, 5–10 cm off it within "
          f"{OFF_AXIS_BAND[0]}–{OFF_AXIS_BAND[1]}")
    print("| S | B | κ as flown | group | on the axis: range (bins out) | 5–10 cm: range (bins "
          "out) | the bins out (Δz centre: ratio) |\n|---:|---:|---:|---|---|---|---|")
    meas = {name: fl.bin_forces([s for f in folders for s in folder_samples[f]],
                                DZ_EDGES, DXY_EDGES) for name, folders in groups.items()}
    for params in scan:
        model = {}
        for gain in (0.0, 1.0):
            flown = as_flown(folder_tracks, folder_samples,
                             dataclasses.replace(params, rotor_inflow_gain=gain), seeds, True)
            model[gain] = {name: fl.bin_forces([s for f in folders
                                                for s in mean_over_seeds(flown, f)],
                                               DZ_EDGES, DXY_EDGES)
                           for name, folders in groups.items()}
        kappa = fit_gain(meas[cal_name], model[0.0][cal_name], model[1.0][cal_name])
        for name in groups:
            zero, one = model[0.0][name], model[1.0][name]
            mod = dataclasses.replace(zero, mean_N=zero.mean_N + kappa * (one.mean_N - zero.mean_N))
            z_on, on, z_off, off = goal_ratios(meas[name], mod)
            out = [f"{z:.3f} on: {r:.2f}" for z, r in zip(z_on, on)
                   if not ON_AXIS_BAND[0] <= r <= ON_AXIS_BAND[1]]
            out += [f"{z:.3f} off: {r:.2f}" for z, r in zip(z_off, off)
                    if not OFF_AXIS_BAND[0] <= r <= OFF_AXIS_BAND[1]]
            n_on = sum(" on:" in o for o in out)
            print(f"| {params.jet_spreading_rate:.3f} | {params.jet_decay_constant:.2f} | "
                  f"{kappa:.3f} | {name} | "
                  f"{on.min():.2f}–{on.max():.2f} ({n_on}) | {off.min():.2f}–{off.max():.2f} "
                  f"({len(out) - n_on}) | {', '.join(out) or '–'} |", flush=True)


def as_flown(folder_tracks: dict[str, list[list[fl.DroneTrack]]],
             folder_samples: dict[str, list[fl.PairSamples]], params: DownwashParams,
             seeds: int, attitude: bool) -> dict[str, list[list[fl.PairSamples]]]:
    """The model as flown: every flight replayed (bullet_swarm.validation.replay; level, or
    tilted as logged with ``attitude``), the force on the lower drone at each of its samples;
    per folder, per seed, per flight."""
    import time
    names = list(folder_tracks)
    flights = [tracks for f in names for tracks in folder_tracks[f]]
    n = sum(len(f) for f in flights)
    params = params.holding_wakes(n)
    out: dict[str, list[list[fl.PairSamples]]] = {f: [] for f in names}
    for seed in range(seeds):
        t0, c0 = time.perf_counter(), time.process_time()
        forces = iter(replay_forces(flights, airframe=FLIGHT_AIRFRAME, params=params, seed=seed,
                                    attitude=attitude))
        for f in names:
            out[f].append([s.with_forces(next(forces)[s.lower, s.sample, 2])
                           for s in folder_samples[f]])
        print(f"as flown ({'tilted as logged' if attitude else 'level'}), seed {seed}: "
              f"{len(flights)} flights, {n} drones replayed in "
              f"{time.perf_counter() - t0:.0f} s wall, {time.process_time() - c0:.0f} s CPU")
    return out


def upper_speed(tracks: list[fl.DroneTrack], s: fl.PairSamples) -> np.ndarray:
    """The upper drone's horizontal speed (k,) m/s at each sample: in still air its wake at
    depth dz trails it by that speed times the wake's travel time to dz."""
    v = np.stack([np.gradient(tr.pos_m[:, :2], tr.t_s, axis=0) for tr in tracks])
    return np.linalg.norm(v[s.upper, s.sample], axis=1)


def upper_tilt_shift(tracks: list[fl.DroneTrack], s: fl.PairSamples) -> np.ndarray:
    """How far aside (k,) m the upper drone's tilt points its jet at the lower drone's depth:
    Δz·tan(tilt), the logged body axis."""
    axis = np.stack([tr.axis for tr in tracks])[s.upper, s.sample]
    return s.dz_m * np.linalg.norm(axis[:, :2], axis=1) / axis[:, 2]


#: Rows of the as-flown table: (Δz bin, Δxy bin) pairs shown, the goals' bins.
FLOWN_DXY_BINS = (0, 1)


def print_as_flown(groups, folder_tracks, folder_samples, flown, grid, lo, hi,
                   params: DownwashParams) -> dict[str, np.ndarray]:
    """Per group and bin: measured, spread over folders, held-still model, as-flown model
    level and tilted as logged (the mean over seeds; ± half the seeds' range), ratios, the
    upper drone's speed and its wake's trail at the bin's depth, and how far aside its tilt
    points its jet there (means over the bin's samples). Returns each group's as-flown bin
    means, tilted as logged (the mean over seeds), for the figure."""
    from bullet_swarm.wake_shape import time_to_travel
    thrust = FLIGHT_AIRFRAME.mass_kg * 9.81
    rho = params.air_density_kgpm3
    v_i = np.sqrt(thrust / 4 / (2 * rho * np.pi * FLIGHT_AIRFRAME.prop_radius_m ** 2))
    u0 = params.emit_speed_factor * v_i
    core = params.jet_decay_constant * np.sqrt(thrust * 4 / (np.pi * rho)) / u0
    print("\n## The model as flown (the flights replayed; held still: the probe's grid)")
    tilted = {}
    for name, folders in groups.items():
        samples = [s for f in folders for s in folder_samples[f]]
        meas, held = fl.bin_forces(samples, DZ_EDGES, DXY_EDGES), fl.bin_forces(
            modelled(samples, grid), DZ_EDGES, DXY_EDGES)
        variants = [np.stack([fl.bin_forces([s for f in folders for s in flown[att][f][k]],
                                            DZ_EDGES, DXY_EDGES).mean_N
                              for k in range(len(flown[att][folders[0]]))])
                    for att in (False, True)]

        def per_sample(quantity, folders=folders):
            return fl.bin_forces([s.with_forces(quantity(tr, s)) for f in folders
                                  for tr, s in zip(folder_tracks[f], folder_samples[f])],
                                 DZ_EDGES, DXY_EDGES).mean_N

        speed, shift = per_sample(upper_speed), per_sample(upper_tilt_shift)
        tilted[name] = variants[1].mean(axis=0)
        print(f"\n### {name}\n")
        print("| Δz (m) | Δxy (m) | samples | measured (N) | spread over folders (N) | held still "
              "(N) | ratio | as flown, level (N) | ratio | as flown, tilted (N) | ratio "
              "| upper's speed (m/s) | its trail (cm) | its tilt's shift (cm) |")
        print("|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
        for i in range(len(DZ_EDGES) - 1):
            for j in FLOWN_DXY_BINS:
                if meas.samples[i, j] < MIN_SAMPLES:
                    continue
                m, h = meas.mean_N[i, j], held.mean_N[i, j]
                flown_cells = " | ".join(
                    f"{v[:, i, j].mean():+.4f} ± {0.5 * np.ptp(v[:, i, j]):.4f} | "
                    f"{v[:, i, j].mean() / m:.2f}" for v in variants)
                mid = 0.5 * (DZ_EDGES[i] + DZ_EDGES[i + 1])
                tau = float(time_to_travel(np.array(mid), u0, core, 2 * u0 * core))
                print(f"| {bin_cells(i, j)} | {meas.samples[i, j]} | {m:+.4f} | "
                      f"{spread_cell(lo, hi, i, j)} | {h:+.4f} | {h / m:.2f} | {flown_cells} | "
                      f"{speed[i, j]:.2f} | {100 * speed[i, j] * tau:.1f} | "
                      f"{100 * shift[i, j]:.1f} |")


def plot(results, folder_samples, groups, grid, plate, out: Path,
         tilted: dict[str, np.ndarray]) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    centre = 0.5 * (DZ_EDGES[:-1] + DZ_EDGES[1:])
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for k, (name, (meas, mod)) in enumerate(results.items()):
        for j, (style, label) in enumerate((("o", "Δxy < 5 cm"), ("s", "5–10 cm"))):
            ok = meas.samples[:, j] >= MIN_SAMPLES
            axes[j].plot(centre[ok], -meas.mean_N[ok, j], style, color=f"C{k}",
                         label=f"measured, {name}")
            axes[j].plot(centre[ok], -mod.mean_N[ok, j], "-", color=f"C{k}", lw=1.2)
            if name in tilted:
                axes[j].plot(centre[ok], -tilted[name][ok, j], "--", color=f"C{k}", lw=1.0)
    for j, title in enumerate(("on axis (Δxy < 5 cm)", "5–10 cm off axis")):
        axes[j].plot(GRID_DZ, -plate[:, 2 * j], ":", color="k", label="earlier model "
                     f"(plate, S = 0.094), Δxy = {0.05 * j:.2f} m")
        axes[j].set_xlabel("upper drone above the lower, Δz (m)")
        axes[j].set_ylabel("downward interaction force on the lower drone (N)")
        axes[j].set_title(f"{title}; lines: the model binned like the flights"
                          + (" (solid: held still, dashed: as flown)" if tilted else ""),
                          fontsize=9)
        axes[j].set_ylim(0, 0.25 if j == 0 else 0.15)
        axes[j].grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(out / "validation_dz.png", dpi=110)

    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    samples = [s for fs in groups.values() for f in fs for s in folder_samples[f]]
    for ax, (z0, z1) in zip(axes, ((0.2, 0.3), (0.3, 0.4), (0.4, 0.5))):
        edges = [z0, z1]
        meas = fl.bin_forces(samples, edges, DXY_FINE)
        mod = fl.bin_forces(modelled(samples, grid), edges, DXY_FINE)
        mid = 0.5 * (DXY_FINE[:-1] + DXY_FINE[1:])
        ok = meas.samples[0] >= MIN_SAMPLES
        ax.plot(mid[ok], -meas.mean_N[0, ok], "o", label="measured, all folders")
        ax.plot(mid[ok], -mod.mean_N[0, ok], "-", label="model, binned alike")
        ax.set_title(f"Δz {z0:.1f}–{z1:.1f} m")
        ax.set_xlabel("horizontal offset Δxy (m)")
        ax.set_ylabel("downward interaction force (N)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "validation_dxy.png", dpi=110)
    print(f"\nplots: {out / 'validation_dz.png'}, {out / 'validation_dxy.png'}")


if __name__ == "__main__":
    main()
