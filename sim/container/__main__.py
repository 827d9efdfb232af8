"""Command line of the container world: ``python -m sim.container {impact,calibrate,teleop,demos,experiment,train,evaluate,teach-online,node,remote,device}``.

Examples
--------
::

    python -m sim.container impact --out impact.csv --seed 1   # then: ftkit-calibrate impact.csv
    python -m sim.container calibrate --out calibration.json   # an ftkit.io calibration file
    python -m sim.container teleop --calibration calibration.json --plot teleop.png   # one demonstration
    python -m sim.container teleop --clock wall --can socketcan:vcan0 --sensor-rate 1000
    python -m sim.container demos --out demos.npz              # 11 positions x 20 demonstrations
    python -m sim.container demos --out small.npz --preset ci  # 2 positions x 4
    python -m sim.container experiment --data demos.npz --out results.json
    python -m sim.container train --data demos.npz --learner lwpls --kind strategy --out lwpls_strategy.npz
    python -m sim.container evaluate --model lwpls_strategy.npz --trials 50 --data demos.npz --out policies.json
    python -m sim.container teach-online --learner lwpr --demos 11 --plot online.png
    python -m sim.container node --can socketcan:vcan0 --key arm.key     # the world as its own sensor node
    python -m sim.container remote --node 127.0.0.1:PORT --key arm.key --can socketcan:vcan0   # its host
    python -m sim.container device --stream 127.0.0.1:PORT --key arm.key --node 127.0.0.1:PORT  # the operator's device

Exit status: 0 success, 1 the work failed, 2 usage errors.
"""

from __future__ import annotations

import argparse
import logging
import os
import sys
import time
from pathlib import Path

__all__ = ["build_parser", "main"]

# ci: 2 positions x 4 (2 strategy + 2 random each: the experiment holds one of each kind out per position)
PRESETS = {"ci": {"positions": 2, "per_position": 4, "time_limit": 20.0},
           "full": {"positions": 11, "per_position": 20, "time_limit": 40.0}}


def _nonneg_int(text: str) -> int:
    value = int(text)
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {text!r}")
    return value


def _pos_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {text!r}")
    return value


def _pos_float(text: str) -> float:
    value = float(text)
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive number, got {text!r}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser (separate so that it can be tested)."""
    parser = argparse.ArgumentParser(prog="python -m sim.container", description=__doc__.split("\n\n")[0])
    parser.add_argument("-v", "--verbose", action="count", default=0, help="log progress to stderr")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("impact", help="record an impact test (CSV for ftkit-calibrate, with .meta.json)")
    p.add_argument("--out", type=Path, required=True, help="CSV file to write")
    p.add_argument("--seed", type=_nonneg_int, default=0, help="random seed (default: %(default)s)")
    p.add_argument("--duration", type=_pos_float, default=30.0, help="seconds (default: %(default)s)")
    p.add_argument("--impacts", type=_pos_int, default=5, help="number of blows (default: %(default)s)")

    p = sub.add_parser("calibrate", help="impact test + payload calibration -> calibration file (JSON)")
    p.add_argument("--out", type=Path, required=True, help="JSON file to write")
    p.add_argument("--seed", type=_nonneg_int, default=0)
    p.add_argument("--poses", type=_pos_int, default=12, help="calibration poses (default: %(default)s)")

    p = sub.add_parser("teleop", help="one demonstration through the devices: CAN sensor, signed haptic stream, "
                       "ftkit's teleoperation loop")
    p.add_argument("--calibration", type=Path, help="calibration file (JSON); by default one is made (some seconds)")
    p.add_argument("--teacher", choices=("strategy", "random"), default="strategy")
    p.add_argument("--position", type=_nonneg_int, default=5, help="initial ball position, 0-10 (default: 5)")
    p.add_argument("--seed", type=_nonneg_int, default=0)
    p.add_argument("--time-limit", type=_pos_float, default=20.0, help="longest demonstration, s (default: 20)")
    p.add_argument("--clock", choices=("simulated", "wall"), default="simulated",
                   help="lockstep on simulated time (fast, reproducible) or real time (default: simulated)")
    p.add_argument("--can", type=_can_address, default="virtual", metavar="virtual|INTERFACE:CHANNEL",
                   help="the sensor's CAN bus: a private virtual bus (default) or e.g. socketcan:vcan0")
    p.add_argument("--sensor-rate", type=_pos_float, default=100.0, help="Hz (default: 100, the paper's; or 1000)")
    p.add_argument("--haptic-rate", type=_pos_float,
                   help="Hz, a multiple of the sensor's (default: the sensor's on the simulated clock, 1000 on the wall)")
    p.add_argument("--key", type=Path, help="the haptic stream's signing key file (default: a fresh key)")
    p.add_argument("--record", type=Path, help="write the demonstration (.npz) as it happens")
    p.add_argument("--plot", type=Path, help="PNG: rendered force vs time with the events, latency histogram")
    p.add_argument("--no-progress", action="store_true", help="no progress line on stderr")

    p = sub.add_parser("demos", help="record teleoperated demonstrations through the devices (.npz, ftkit's "
                       "demonstration format)")
    p.add_argument("--out", type=Path, required=True, help=".npz file to write")
    p.add_argument("--preset", choices=sorted(PRESETS), default="full",
                   help="sizes: full (11 x 20, the paper) or ci (2 x 4); options below override it")
    p.add_argument("--positions", type=_pos_int, help="initial ball positions (1-11)")
    p.add_argument("--per-position", type=_pos_int, help="demonstrations per position (>= 2)")
    p.add_argument("--time-limit", type=_pos_float, help="longest demonstration, s")
    p.add_argument("--seed", type=_nonneg_int, default=0)
    p.add_argument("--workers", type=_pos_int, default=min(2, os.cpu_count() or 1),
                   help="processes (default: %(default)s)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar on stderr")

    p = sub.add_parser("experiment", help="train LWPLS/LWPR on demonstrations, report the paper's tables")
    p.add_argument("--data", type=Path, required=True, help="demonstrations (.npz from 'demos')")
    p.add_argument("--out", type=Path, required=True, help="results JSON to write")
    p.add_argument("--seed", type=_nonneg_int, default=0)
    p.add_argument("--trials", type=_nonneg_int, default=1,
                   help="closed-loop trials per position and learner (default: %(default)s; 0 skips)")

    from sim.container._policy_cli import add_commands

    add_commands(sub)  # train, evaluate, teach-online: each sets its handler

    from sim.container._node import add_commands as add_node_commands

    add_node_commands(sub)  # node, remote, device: the world as a sensor node of its own, its host, the device
    return parser


def _can_address(text: str) -> str:
    from sim.container._teleop import parse_can

    try:
        parse_can(text)
    except (TypeError, ValueError) as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def _progress_bar(done: int, total: int, *, start: float, stream=sys.stderr) -> None:
    width = 30
    filled = int(width * done / total)
    elapsed = time.perf_counter() - start
    eta = elapsed / done * (total - done) if done else 0.0
    stream.write(f"\r[{'#' * filled}{'.' * (width - filled)}] {done}/{total}  {elapsed:5.0f} s  eta {eta:4.0f} s")
    if done == total:
        stream.write("\n")
    stream.flush()


def _impact(args) -> int:
    from ftkit.io import atomic_write_text, save_json
    from sim.container._impact import run_impact_test, to_csv

    rec = run_impact_test(seed=args.seed, duration=args.duration, n_impacts=args.impacts)
    atomic_write_text(args.out, to_csv(rec.t, rec.wrench))
    meta_path = args.out.with_name(args.out.name + ".meta.json")
    save_json(meta_path, rec.meta, kind="impact_recording_meta")
    print(f"wrote {args.out} and {meta_path}: {rec.t.size} samples at {rec.fs:g} Hz, "
          f"{len(rec.onsets)} blows, model fundamental {rec.fundamental_hz:.4f} Hz "
          f"(damping ratio {rec.fundamental_damping:.4f})")
    return 0


def _calibrate(args) -> int:
    from ftkit.io import save_calibration
    from sim.container._calibration import calibrate_world

    cal = calibrate_world(seed=args.seed, n_poses=args.poses)
    save_calibration(args.out, cal)
    imp, pay = cal.notes["impact"], cal.notes["payload"]
    print(f"fundamental  identified {imp['fundamental_hz']:.4f} Hz, model {imp['model_fundamental_hz']:.4f} Hz "
          f"({100 * imp['rel_error']:+.2f} %)")
    print(f"payload      mass {pay['mass_kg']:.4f} kg (true {pay['true_mass_kg']:.4f}, "
          f"{100 * pay['mass_rel_error']:.3f} %), centre of mass error {1000 * pay['com_error_m']:.2f} mm")
    print(f"wrote {args.out}")
    return 0


def _teleop(args) -> int:
    from sim.container._liveview import summary_lines
    from sim.container._teleop import run_teleop

    if args.position > 10:
        raise _Usage(f"--position must be at most 10, got {args.position}")
    if args.haptic_rate is not None:
        ratio = args.haptic_rate / args.sensor_rate
        if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise _Usage(f"--haptic-rate must be a multiple of --sensor-rate {args.sensor_rate:g}, "
                         f"got {args.haptic_rate:g}")
    report = run_teleop(args.calibration, teacher=args.teacher, position=args.position, seed=args.seed,
                        time_limit=args.time_limit, clock=args.clock, can=args.can, sensor_rate_hz=args.sensor_rate,
                        haptic_rate_hz=args.haptic_rate, signing=args.key, record=args.record, plot=args.plot,
                        live=not args.no_progress)
    print(f"teleop: {args.teacher} teacher from position {args.position}, {args.clock} clock, CAN {args.can}, "
          f"sensor {report.sensor_rate_hz:g} Hz, haptic {report.haptic_rate_hz:g} Hz, signed stream")
    for line in summary_lines(report):
        print(line)
    for path in (args.record, args.plot):
        if path is not None:
            print(f"wrote {path}")
    return 0


def _demos(args) -> int:
    from sim.container._demos import collect_demonstrations, duration

    preset = PRESETS[args.preset]
    positions = args.positions if args.positions is not None else preset["positions"]
    per = args.per_position if args.per_position is not None else preset["per_position"]
    limit = args.time_limit if args.time_limit is not None else preset["time_limit"]
    if positions > 11:
        raise _Usage(f"--positions must be at most 11, got {positions}")
    if per < 2:
        raise _Usage(f"--per-position must be at least 2, got {per}")
    from ftkit.io import check_output_path

    target = check_output_path(args.out)
    start = time.perf_counter()
    progress = None if args.no_progress else (lambda d, t: _progress_bar(d, t, start=start))
    # the workers' crash-safe recordings go beside the output until it is written
    demo_set = collect_demonstrations(n_positions=positions, per_position=per, seed=args.seed,
                                      time_limit=limit, workers=args.workers, progress=progress,
                                      scratch=target.parent)
    demo_set.save(args.out)
    elapsed = time.perf_counter() - start
    for kind in ("strategy", "random"):
        ds = demo_set.select(kind=kind)
        if len(ds):
            ok = [d for d in ds if d.labels["success"]]
            mean_t = sum(duration(d) for d in ok) / len(ok) if ok else float("nan")
            print(f"{kind:9s} {len(ok)}/{len(ds)} emptied, mean time to empty {mean_t:.2f} s")
    print(f"wrote {args.out}: {len(demo_set)} demonstrations in {elapsed:.1f} s")
    return 0


def _experiment(args) -> int:
    from ftkit.io import DemoSet
    from sim.container._experiment import format_tables, run_experiment, save_results

    demo_set = DemoSet.load(args.data)
    results = run_experiment(demo_set, seed=args.seed, closed_loop_trials=args.trials)
    command = ["python", "-m", "sim.container", "experiment", "--data", args.data, "--out", args.out,
               "--seed", args.seed, "--trials", args.trials]
    save_results(args.out, results, command=command, data=args.data)
    print(format_tables(results))
    print(f"wrote {args.out}")
    return 0


class _Usage(Exception):
    pass


def main(argv: list[str] | None = None) -> int:
    """Run the command line; return the exit status."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    logging.basicConfig(level=logging.WARNING - 10 * min(args.verbose, 2), stream=sys.stderr,
                        format="%(levelname)s %(name)s: %(message)s")
    from ftkit.errors import FtkitError

    handlers = {"impact": _impact, "calibrate": _calibrate, "teleop": _teleop, "demos": _demos,
                "experiment": _experiment}
    try:
        return handlers.get(args.command, getattr(args, "handler", None))(args)
    except _Usage as exc:
        parser.print_usage(sys.stderr)
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (FtkitError, OSError, ValueError, ImportError, RuntimeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
