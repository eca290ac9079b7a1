"""Command line: ``python -m bullet_swarm.fly SCENARIO --uris URI ...`` or ``--dry-run``.

Flies the scenario's swarm: one Crazyflie per agent, in the order of ``--uris``, through
the bridge (bullet_swarm/fly/bridge.py), or, with ``--dry-run``, the scenario's simulated
drones behind a modelled radio (bullet_swarm/fly/simlink.py), at the same wall-clock pace.
Every flight is a run folder (bullet_swarm/fly/record.py). Exit codes:

* 0: flown to the end and landed;
* 2: bad input (scenario, flag, output folder), or no radio / no drone / no cflib: one line,
  nothing flown;
* 3: landed early by a safety rule or an error (the summary's ``flight.ended_by`` says which);
* 128 + the signal's number when stopped by a signal (130 Ctrl-C, 143 SIGTERM): landed first.
"""

from __future__ import annotations

import math
import signal
import sys
import time
from typing import TYPE_CHECKING

from bullet_swarm import extras
from bullet_swarm import scenario as scenario_mod
from bullet_swarm.fly.link import LinkUnavailable
from bullet_swarm.output.paths import FOLDER_TO_CREATE, OutputError, new_run_dir, path_arg
from bullet_swarm.run import EXIT_BAD_INPUT, ArgumentParser, one_line_warnings
from bullet_swarm.scenario import ScenarioError
from bullet_swarm.sim import signals

if TYPE_CHECKING:                 # imported where a flight starts (radio: with the fly extra)
    from bullet_swarm.fly.radio import CflibLink
    from bullet_swarm.fly.simlink import SimLink

EXIT_LANDED_EARLY = 3


def parse_args(argv=None):
    ap = ArgumentParser(prog="python -m bullet_swarm.fly",
                        description="Fly a scenario's swarm on Crazyflies (cflib), or dry-run "
                        "it against the simulator at wall-clock pace.")
    ap.add_argument("scenario", help="scenario name or path to a .toml file")
    ap.add_argument("--uris", nargs="+", metavar="URI", help="one Crazyflie per agent, in "
                    "agent order, e.g. radio://0/80/2M/E7E7E7E701 (default: none; give "
                    "these or --dry-run)")
    ap.add_argument("--dry-run", action="store_true", help="fly the simulated drones behind "
                    "a modelled radio instead (no radio needed; default: off)")
    ap.add_argument("--latency-ms", type=float, default=10.0, metavar="MS",
                    help="the radio's one-way latency, ms: the setpoints' lead, and the dry "
                    "run's modelled delay (default: 10)")
    ap.add_argument("--loss", type=float, default=0.0, metavar="P", help="dry run: the "
                    "probability that a packet is lost, either way, in [0, 1) (default: 0)")
    ap.add_argument("--duration", type=float, metavar="S",
                    help="controlled flight time, s (default: the scenario's duration_s)")
    ap.add_argument("--fence", type=float, nargs=6, metavar=("X0", "Y0", "Z0", "X1", "Y1", "Z1"),
                    help="geofence corners, m (default: the curve's and starts' box + 0.5 m)")
    ap.add_argument("--min-separation", type=float, metavar="M", help="closest two drones "
                    "may come (3D), m (default: agents.radius_m)")
    ap.add_argument("--link-timeout", type=float, metavar="S", help="oldest a drone's state "
                    "may be, s (default: 0.1)")
    ap.add_argument("--takeoff", type=float, default=2.5, metavar="S",
                    help="takeoff and approach durations, s each (default: 2.5)")
    ap.add_argument("--land", type=float, default=3.0, metavar="S",
                    help="landing duration, s (default: 3)")
    ap.add_argument("--out", type=path_arg(FOLDER_TO_CREATE), metavar="DIR",
                    help="run folder (default: "
                    "videos/<scenario>-<avoidance>-seed<seed>-<date>-<time>)")
    ap.add_argument("--quiet", action="store_true", help="no summary table (default: shown)")
    return ap.parse_args(argv)


def _check(args) -> str | None:
    if (args.uris is None) == (not args.dry_run):
        return "give --uris (one per agent) or --dry-run"
    if args.dry_run and args.uris:
        return "give --uris or --dry-run, not both"
    if not 0.0 <= args.loss < 1.0:
        return f"--loss {args.loss}: must be in [0, 1)"
    if not 0 <= args.latency_ms < math.inf:
        return f"--latency-ms {args.latency_ms}: must be a finite number >= 0"
    for name in ("min_separation", "link_timeout"):
        value = getattr(args, name)
        if value is not None and not 0 < value < math.inf:
            return f"--{name.replace('_', '-')} {value}: must be a finite number > 0"
    if not (0 < args.takeoff < math.inf and 0 < args.land < math.inf):
        return "--takeoff and --land must be finite numbers > 0 s"
    if args.fence is not None and not all(math.isfinite(x) for x in args.fence):
        return f"--fence {args.fence}: must be finite numbers, m"
    if args.fence is not None and not all(a < b for a, b in zip(args.fence[:3], args.fence[3:])):
        return f"--fence {args.fence}: each lower corner must be below the upper one"
    return None


def main(argv=None) -> int:
    one_line_warnings()
    args = parse_args(argv)
    problem = _check(args)
    if problem:
        print(f"error: python -m bullet_swarm.fly: {problem}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        sc = scenario_mod.with_overrides(scenario_mod.load(args.scenario),
                                         {"video.enabled": False}, origin="command-line",
                                         duration_s=args.duration)
        if args.uris is not None and len(args.uris) != sc.agents.count:
            raise ScenarioError(sc.source, "agents.count", sc.agents.count,
                                f"--uris gives {len(args.uris)} drones: give one per agent")
        from bullet_swarm.fly.onboard import as_flown
        sc = as_flown(sc)           # the flight controller the drones fly, recorded as such
    except ScenarioError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    with signals.stop_on_signals():
        try:
            return _fly(args, sc)
        except KeyboardInterrupt as exc:
            print(f"bullet_swarm: stopped by {signals.signal_name(exc)} before takeoff",
                  file=sys.stderr)
            return signals.exit_code(signals.received() or signal.SIGINT)


def _fly(args, sc) -> int:
    from bullet_swarm.fly.bridge import Bridge, FlightConfig
    from bullet_swarm.fly.record import save_flight, write_scenario
    from bullet_swarm.fly.safety import Rules

    latency_s = args.latency_ms / 1000.0
    try:
        if args.dry_run:
            from bullet_swarm.fly.simlink import SimLink
            # (either one is the bridge's link and its state source)
            dry = SimLink(sc, latency_s=latency_s, loss=args.loss, seed=sc.seed)
            link: SimLink | CflibLink = dry
            about = {"link": "dry-run", "latency_s": latency_s, "loss": args.loss,
                     "controller": dry.controller}
        else:
            from bullet_swarm.fly.onboard import flown_controller
            from bullet_swarm.fly.radio import CflibLink
            link = CflibLink(args.uris, controller=flown_controller(sc))
            about = {"link": "radio", "uris": list(args.uris), "latency_s": latency_s,
                     "controller": flown_controller(sc)}
    except LinkUnavailable as exc:
        print(f"error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    try:
        try:
            out_dir = new_run_dir(args.out, sc)
        except OutputError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return EXIT_BAD_INPUT
        write_scenario(sc, out_dir)
        rules = Rules.for_scenario(sc, fence=args.fence, min_separation_m=args.min_separation,
                                   link_timeout_s=args.link_timeout)
        config = FlightConfig(takeoff_s=args.takeoff, approach_s=args.takeoff,
                              land_s=args.land, latency_s=latency_s)
        # the dry run simulates its world while the bridge sleeps (SimLink.sleep)
        sleep = dry.sleep if args.dry_run else time.sleep
        flight = Bridge(sc, link, link, rules, config, sleep=sleep).fly()
    finally:
        link.close()
    summary = save_flight(sc, flight, out_dir, about)
    f = summary["flight"]
    if not args.quiet:
        from bullet_swarm.run import summary_table
        print(f"\n{sc.name} ({about['link']}): {flight.ended_by}")
        print(summary_table(summary))
        print(f"  deadlines missed  {f['deadlines_missed']} of {f['ticks']} ticks; state age "
              f"p95 {1000 * (f['state_age_p95_s'] or 0):.1f} ms")
        print(f"  outputs in {out_dir}")
    extras.say_skipped(summary.get("plots_skipped"))
    if flight.stopped_by is not None:
        return signals.exit_code(getattr(signal, flight.stopped_by))
    if flight.landed_early:
        print(f"bullet_swarm: landed early: {flight.ended_by}", file=sys.stderr)
        return EXIT_LANDED_EARLY
    return 0


if __name__ == "__main__":
    sys.exit(main())
