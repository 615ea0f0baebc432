"""The ``omni-hil`` command. ``main(argv) -> exit code``; 2 for bad usage or a bad config."""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from datetime import datetime
from pathlib import Path

from . import __version__
from .config import ConfigError, OmniConfig, load_config, parse_overrides

EXIT_OK, EXIT_FAIL, EXIT_USAGE = 0, 1, 2


def _positive_seconds(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not a number: {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a positive number of seconds, got {text!r}")
    return v


def _add_config_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--config", metavar="FILE", help="YAML config (default: configs/default.yaml)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", dest="overrides",
                   help="override one config field, e.g. --set loop.rate_hz=1000 (repeatable)")


def _load(args: argparse.Namespace) -> OmniConfig:
    return load_config(args.config, parse_overrides(args.overrides))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="omni-hil", description="PHANToM Omni hardware-in-the-loop controller")
    parser.add_argument("--version", action="version", version=f"omni-hil {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    p = sub.add_parser("sim", help="lock-step simulation of the paper's experiment in simulated time")
    _add_config_args(p)
    p.add_argument("--duration", type=_positive_seconds, default=130.0, metavar="S",
                   help="simulated seconds (default 130, the paper's run)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: out/sim-<time>)")

    p = sub.add_parser("run", help="the controller daemon: serve the device over Zenoh until SIGTERM")
    _add_config_args(p)
    p.add_argument("--out", metavar="DIR", help="write DIR/summary.json at exit")
    p.add_argument("--duration", type=_positive_seconds, metavar="S", help="stop after S seconds (default: run until signalled)")

    p = sub.add_parser("ctl", help="ask a running daemon: status, enable, disable, reset")
    p.add_argument("request", choices=["status", "enable", "disable", "reset"])
    _add_config_args(p)
    p.add_argument("--timeout", type=_positive_seconds, metavar="S", help="wait at most S seconds for the answer")

    p = sub.add_parser("demo", help="emulator and daemon as two real processes on loopback, in real time")
    _add_config_args(p)
    p.add_argument("--duration", type=_positive_seconds, default=30.0, metavar="S", help="seconds enabled (default 30)")
    p.add_argument("--rate", type=_positive_seconds, metavar="HZ", help="loop rate (default: loop.rate_hz)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: out/demo-<time>)")

    p = sub.add_parser("check-config", help="validate a config file and print it as resolved")
    _add_config_args(p)
    return parser


def cmd_sim(args: argparse.Namespace) -> int:
    from . import sim
    from .summary import format_table

    cfg = _load(args)
    out = Path(args.out) if args.out else Path("out") / datetime.now().strftime("sim-%Y%m%d-%H%M%S")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        print(f"omni-hil sim: cannot create output directory {out}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    recorder = None
    if cfg.recording.enabled:
        from .recorder import Recorder

        recorder = Recorder(cfg, out, "sim", "sim")
    t0 = time.perf_counter()
    try:
        summary = sim.run(cfg, args.duration, recorder=recorder)
    finally:
        rec = recorder.close() if recorder is not None else None
    wall = time.perf_counter() - t0
    path = out / "summary.json"
    path.write_text(json.dumps(summary, indent=2, sort_keys=True) + "\n", encoding="utf-8")
    print(f"omni-hil sim: {args.config or 'default config'}, {summary['duration_s']:g} s simulated")
    print(format_table(summary))
    print(f"  {'speed':<24}  {summary['duration_s'] / wall:.1f}x real time ({wall:.2f} s wall)")
    print(f"wrote {path}")
    if rec is not None:
        if rec["error"]:
            print(f"omni-hil sim: recording failed: {rec['error']}", file=sys.stderr)
        for f in rec["files"]:
            print(f"wrote {f} ({rec['messages_written']} messages, {rec['records_dropped']} records dropped)")
    return EXIT_OK


def cmd_check_config(args: argparse.Namespace) -> int:
    import yaml

    cfg = _load(args)
    print(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False), end="")
    return EXIT_OK


def cmd_run(args: argparse.Namespace) -> int:
    from .daemon import Daemon
    from .transport import TransportError

    cfg = _load(args)
    try:
        return Daemon(cfg, Path(args.out) if args.out else None).run(args.duration)
    except TransportError as exc:
        print(f"omni-hil run: {exc}", file=sys.stderr)
        return EXIT_FAIL


def cmd_ctl(args: argparse.Namespace) -> int:
    from . import ctl

    cfg = _load(args)
    try:
        reply = ctl.request(cfg, args.request, args.timeout)
    except ctl.NoDaemon as exc:
        print(f"omni-hil ctl: {exc}", file=sys.stderr)
        return EXIT_FAIL
    print(json.dumps(reply, indent=2, sort_keys=True))
    return EXIT_OK if reply.get("ok") else EXIT_FAIL


def cmd_demo(args: argparse.Namespace) -> int:
    from . import demo
    from .summary import format_table

    overrides = parse_overrides(args.overrides)
    if args.rate is not None:
        overrides["loop.rate_hz"] = args.rate
    cfg = load_config(args.config, overrides)
    out = Path(args.out) if args.out else Path("out") / datetime.now().strftime("demo-%Y%m%d-%H%M%S")
    try:
        s = demo.run(cfg, args.duration, out)
    except RuntimeError as exc:
        print(f"omni-hil demo: {exc} (logs in {out})", file=sys.stderr)
        return EXIT_FAIL
    print(f"omni-hil demo: emulator and daemon over Zenoh, {s['duration_s']:g} s running")
    print(format_table(s))
    print(format_timing(s))
    print(f"wrote {out / 'summary.json'}")
    return EXIT_OK


def format_timing(s: dict) -> str:
    def pct(d: dict) -> str:
        if d.get("p50") is None:
            return "—"
        return f"p50 {d['p50']:.0f}  p99 {d['p99']:.0f}  max {d['max']:.0f} µs"

    rows = [("deadline misses", str(s["deadline_misses"])), ("sequence gaps", str(s["seq_gaps"])),
            ("reply latency", pct(s["latency_us"])), ("compute", pct(s["compute_us"]))]
    return "\n".join(f"  {k:<24}  {v}" for k, v in rows)


COMMANDS = {"sim": cmd_sim, "run": cmd_run, "ctl": cmd_ctl, "demo": cmd_demo, "check-config": cmd_check_config}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except ConfigError as exc:
        print(f"omni-hil {args.command}: config error: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
