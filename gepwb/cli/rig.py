"""``gepwb rig steady|prbs|square|ras|rgs|uncertainty``: the rig emulator's test protocols.

Each protocol writes ``DIR/NAME.csv`` (default NAME: steady_state, prbs, square, ras, rgs) and
``DIR/NAME.meta.json`` (units, parameters, seed, gepwb version, engine parameters with their
sources, calibration). ``uncertainty`` prints the §7.5 / Table 7.2 report.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

from gepwb.cli.common import positive_int
from gepwb.cli.options import Formatter
from gepwb.data import write_csv


def _common(p: argparse.ArgumentParser, dynamic: bool) -> None:
    p.add_argument("--seed", type=int, default=0, help="random seed (signal and noise)")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--name", default=None, help="file stem (default: the protocol's name)")
    if dynamic:
        p.add_argument("--n-samples", type=positive_int, default=None,
                       help="samples in the record (default: the protocol's)")
        p.add_argument("--sample-time", type=float, default=0.05, help="sampling time, s")
        p.add_argument("--speed", type=float, default=2500.0, help="held speed, rpm")
        p.add_argument("--spark-advance", type=float, default=10.0, help="spark advance, deg BTDC")
        p.add_argument("--low", type=float, default=None,
                       help="lowest throttle, %% (default: the protocol's)")
        p.add_argument("--high", type=float, default=None,
                       help="highest throttle, %% (default: the protocol's)")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("rig", help="run the rig emulator's test protocols (thesis Ch. 7)")
    inner = p.add_subparsers(dest="protocol", metavar="PROTOCOL", required=True)

    s = inner.add_parser("steady", formatter_class=Formatter,
                         help="§7.3 steady-state test (81 points by default)")
    _common(s, dynamic=False)
    s.add_argument("--speeds", type=float, nargs="+", default=None,
                   help="speeds, rpm (default: 3500..1500 in 250 rpm steps)")
    s.add_argument("--throttles", type=float, nargs="+", default=None,
                   help="throttles, %% (default: 50 75 100)")
    s.add_argument("--spark-advances", type=float, nargs="+", default=None,
                   help="spark advances, deg (default: 10 5 0)")
    s.add_argument("--fuel-interval", type=float, default=60.0, help="fuel scale interval, s")
    s.set_defaults(func=_run, kind="steady")

    d = inner.add_parser("prbs", formatter_class=Formatter,
                         help="§7.4 PRBS throttle test (2000 samples)")
    _common(d, dynamic=True)
    d.add_argument("--bit-samples", type=positive_int, default=10, help="samples per bit")
    d.set_defaults(func=_run, kind="prbs")

    q = inner.add_parser("square", formatter_class=Formatter,
                         help="§8.2.3.5 square-wave validation test")
    _common(q, dynamic=True)
    q.add_argument("--period-samples", type=positive_int, default=100,
                   help="samples per square-wave period")
    q.set_defaults(func=_run, kind="square")

    r = inner.add_parser("ras", formatter_class=Formatter,
                         help="random-amplitude throttle signal (§9.1 item 4)")
    _common(r, dynamic=True)
    r.add_argument("--hold-min", type=positive_int, default=5,
                   help="shortest hold of a level, samples")
    r.add_argument("--hold-max", type=positive_int, default=20,
                   help="longest hold of a level, samples")
    r.set_defaults(func=_run, kind="ras")

    g = inner.add_parser("rgs", formatter_class=Formatter,
                         help="random Gaussian throttle signal (§9.1 item 4)")
    _common(g, dynamic=True)
    g.add_argument("--mean", type=float, default=None, help="mean throttle, %% (default: 40)")
    g.add_argument("--std", type=float, default=None, help="std of throttle, %% (default: 8)")
    g.add_argument("--hold-samples", type=positive_int, default=10,
                   help="samples each drawn level is held")
    g.set_defaults(func=_run, kind="rgs")

    u = inner.add_parser("uncertainty", formatter_class=Formatter,
                         help="§7.5 uncertainty analysis (Table 7.2)")
    u.set_defaults(func=_uncertainty)


def protocol_kwargs(args: argparse.Namespace) -> dict:
    """The protocol function's keyword arguments from the parsed options."""
    if args.kind == "steady":
        kw = {"fuel_interval_s": args.fuel_interval}
        for opt, key in (("speeds", "speeds"), ("throttles", "throttles"),
                         ("spark_advances", "spark_advances")):
            if getattr(args, opt) is not None:
                kw[key] = getattr(args, opt)
        return kw
    kw = {"sample_time_s": args.sample_time, "speed_rpm": args.speed,
          "spark_advance_deg": args.spark_advance}
    names = {"prbs": ("bit_samples",), "square": ("period_samples",),
             "ras": ("hold_min", "hold_max"), "rgs": ("mean", "std", "hold_samples")}
    for key in ("n_samples", "low", "high", *names[args.kind]):
        if getattr(args, key) is not None:
            kw[key] = getattr(args, key)
    return kw


def _run(args: argparse.Namespace) -> int:
    from rig import protocols

    t0 = time.perf_counter()
    ds = protocols.PROTOCOLS[args.kind](args.seed, **protocol_kwargs(args))
    stem = args.name or protocols.FILE_NAMES[args.kind]
    path = Path(args.out) / f"{stem}.csv"
    write_csv(path, ds.columns, ds.values, meta=ds.meta)
    print(f"wrote {path} ({ds.n_rows} rows) in {time.perf_counter() - t0:.1f} s")
    return 0


def _uncertainty(args: argparse.Namespace) -> int:
    from rig.uncertainty import uncertainty_report

    print(uncertainty_report())
    return 0
