"""The ``omni-hil`` command. ``main(argv) -> exit code``; 2 for bad usage or a bad config."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from datetime import datetime
from pathlib import Path

from omni_hil import __version__, commands
from omni_hil.commands._common import out_dir as _out_dir
from omni_hil.runtime import cli_args
from omni_hil.runtime.cli_args import (
    add_config_args, positive_hz, positive_int, positive_mm, positive_rad_s, positive_seconds,
)
from omni_hil.control.faults import Fault
from omni_hil.control.metrics import format_table, format_timing
from omni_hil.config import ConfigError, override_labels, parse_overrides, with_overrides
from omni_hil.runtime.security import SecurityError

from omni_hil.runtime.cli_args import EXIT_FAIL, EXIT_OK, EXIT_USAGE


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="omni-hil", description="PHANToM Omni hardware-in-the-loop controller")
    parser.add_argument("--version", action="version", version=f"omni-hil {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for command in commands.COMMANDS:
        command.add_arguments(sub.add_parser(command.NAME, help=command.HELP, description=command.DESCRIPTION))
    for add in (_ctl_parser, _demo_parser, _replay_parser, _analyze_parser,
                _compare_parser, _robustness_parser, _excite_parser, _identify_parser, _twin_parser, _bench_parser,
                _router_parser, _check_config_parser, _conformance_parser):
        add(sub)
    return parser


def _ctl_parser(sub) -> None:
    p = sub.add_parser("ctl", help="ask a running daemon: status, enable, disable, reset", description=(
        "Ask a running daemon (omni-hil run) over Zenoh: status, enable (arm: it runs once the arm is "
        "still), disable, reset (after a fault). Prints the daemon's JSON answer; writes nothing. Exit 1 "
        "if refused or if no daemon answered within --timeout (default daemon.ctl_timeout_s)."))
    p.add_argument("request", choices=["status", "enable", "disable", "reset"])
    add_config_args(p)
    p.add_argument("--timeout", type=positive_seconds, metavar="S", help="wait at most S seconds for the answer")


def _demo_parser(sub) -> None:
    p = sub.add_parser("demo", help="emulator and daemon as two real processes on loopback, in real time", description=(
        "omni-emulator and omni-hil run as two processes over Zenoh on loopback, in real time: the "
        "link, enable, --duration seconds running (a bar on a terminal), then the table of the "
        "daemon's summary with its timing. Writes DIR/summary.json, the daemon's log DIR/run-<time>.mcap, "
        "DIR/config.yaml and the two processes' output (emulator.log, daemon.log). Takes --duration "
        "(30 s) plus a few seconds to start; a run that faults ends there, exit 1."))
    add_config_args(p)
    p.add_argument("--duration", type=positive_seconds, default=30.0, metavar="S", help="seconds enabled (default 30)")
    p.add_argument("--rate", type=positive_hz, metavar="HZ", help="loop rate (default: loop.rate_hz)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: out/demo-<time>)")
    p.add_argument("--foxglove", action="store_true", help="the daemon streams its channels live to Foxglove")
    p.add_argument("--plant-set", metavar="KEY=VALUE", action="append", dest="plant_overrides", help=(
        "an emulator.* field for the emulator process alone (repeatable): an arm the daemon's config does not know"))


def _replay_parser(sub) -> None:
    p = sub.add_parser("replay", help="run a log's recorded inputs through the controller again, compare bit for bit",
                       description=(
        "Re-run a log's recorded inputs through the controller and the daemon's decisions and compare "
        "them with the recorded ones, bit for bit (exit 1 on a divergence); writes nothing. With --config "
        "or --set: what-if, the recorded inputs re-run open loop with another config, written to a new "
        "MCAP, <log>-whatif.mcap beside the log (or in --out). Faster than real time: seconds for a run "
        "of minutes."))
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--check", action="store_true", help="only compare (the default); exit 1 on a divergence")
    p.add_argument("--config", metavar="OTHER", help="what-if: re-run the recorded inputs with this config and write a new MCAP")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", dest="overrides", help="what-if override of one field")
    p.add_argument("--out", metavar="DIR", help="where the what-if MCAP goes (default: beside the log)")


def _analyze_parser(sub) -> None:
    p = sub.add_parser("analyze", help="metrics.json and the paper's figures from a log", description=(
        "A log's metrics (those of the run's summary, computed from the log alone) and the paper's "
        "figures (Fig. 3-6) and timing.png: prints the table, writes DIR/metrics.json and the figures in DIR. "
        "Seconds for a run of minutes; a bar on a terminal."))
    p.add_argument("log", metavar="LOG.mcap")
    p.add_argument("--out", metavar="DIR", help="output directory (default: <log>-analysis beside the log)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _compare_parser(sub) -> None:
    p = sub.add_parser("compare", help="runs side by side from their logs: metrics with deltas, config differences",
                       description=(
        "Compare runs from their logs alone: the summary metrics one column per run with deltas "
        "against the first run (computed as analyze computes them, so sim, demo and daemon logs "
        "alike), the recorded config's differences from the first run's, and with --out the "
        "overlaid figures. A RUN is a log or a run directory: a run is read whole, its first file "
        "and the rotation's continuations beside it (stem-001.mcap ...) in order; a continuation "
        "named alone is read alone; a directory holding two runs is refused (name the file)."))
    p.add_argument("runs", nargs="+", metavar="RUN", help="a log (.mcap) or a run directory holding one")
    p.add_argument("--out", metavar="DIR", help="write compare_error.png and compare_torque.png to DIR (default: no figures)")
    p.add_argument("--json", metavar="FILE", help="write everything printed, each run's metrics and the figures' paths to FILE")


def _robustness_parser(sub) -> None:
    p = sub.add_parser("robustness", help=(
        "the lock-step sim over a family of plants, in parallel: a table, robustness.json and the map; "
        "--margin: how far the plant can move before the loop fails"), description=(
        "The lock-step sim of the config over a family of plausible plants, in parallel: which hold "
        "within the bounds. Prints a table, writes DIR/robustness.json and the map (robustness_map.png). The default "
        "family (123 plants of 40 s) takes about 25 s on 2 cores at 100 Hz, 97 s at 1 kHz. --margin "
        "instead bisects the config's own plant (torque unit, Coulomb and viscous friction, command "
        "delay) to where the loop fails: up to nine sims of --duration per search, about 10 s at 100 Hz."))
    add_config_args(p)
    which = p.add_mutually_exclusive_group()
    which.add_argument("--family", choices=["default", "small"], help=(
        "a built-in family (default: default, a grid on friction, inertia and mass plus random corners; "
        "small: a handful, for a quick look)"))
    which.add_argument("--plants", metavar="FILE", help="a YAML plant file: plants: [{name, set: {emulator.KEY: VALUE}}]")
    p.add_argument("--margin", action="store_true", help=(
        "instead of a family: bisect the torque unit, Coulomb and viscous friction and the command delay of the "
        "config's own plant to where the loop fails, and print those margins"))
    p.add_argument("--duration", type=positive_seconds, default=40.0, metavar="S", help="simulated seconds per run (default 40)")
    p.add_argument("--jobs", type=positive_int, metavar="N", help="parallel processes (default: every core this process may use)")
    p.add_argument("--max-rms-mm", type=positive_mm, default=0.1, metavar="MM",
                   help="a plant passes with an rms error of the arm's true pose at most this, over loop.error_window_s (default 0.1)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: out/robustness-<time>)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _excite_parser(sub) -> None:
    p = sub.add_parser("excite", help="design an excitation trajectory for identify: a config that runs it",
                       description=(
        "Design an excitation motion for omni-hil identify: Fourier coefficients that make the "
        "regressor well conditioned within the joint, speed and torque limits, searched from 4 random "
        "starts (--seed). Writes --out, a config fragment that extends --config and runs the motion "
        "(omni-hil run --config FILE). The search takes 1 to 3 minutes for the default --duration 60 "
        "(72 s and 153 s measured on a shared 2-core VM), longer in proportion to --duration; its "
        "progress is on stderr (a bar on a terminal, else a line per start)."))
    add_config_args(p)
    p.add_argument("--duration", type=positive_seconds, default=60.0, metavar="S", help="the trajectory's length (default 60); the search takes longer in proportion")
    p.add_argument("--seed", type=int, default=1, metavar="N",
                   help="the search's seed (default 1); another seed gives another motion, to validate on")
    p.add_argument("--out", metavar="FILE", required=True, help="the config fragment to write (e.g. exc.yaml)")


def _identify_parser(sub) -> None:
    p = sub.add_parser("identify", help="the unit's dynamics from its logs: twin.yaml, identification.json, figures",
                       description=(
        "The unit's dynamics (the base parameters of the model linear in them) fitted by least squares "
        "to its logs, validated on --validate's. Prints the parameters with their standard errors and "
        "the residuals; writes DIR/identification.json, DIR/twin.yaml (the plant for the emulator) and "
        "DIR/identify_*.png. Seconds. Exit 1 when no twin could be made or its mass matrix is not positive definite."))
    p.add_argument("logs", nargs="+", metavar="LOG", help="logs to fit (.mcap)")
    p.add_argument("--validate", action="extend", nargs="+", default=[], metavar="LOG",
                   help="logs to validate on (not fitted)")
    p.add_argument("--out", metavar="DIR", required=True, help="output directory")
    p.add_argument("--cutoff-hz", type=positive_hz, default=6.0, metavar="HZ",
                   help="the zero-phase low-pass on θ and τ before differentiating (default 6)")
    p.add_argument("--min-speed", type=positive_rad_s, default=0.1, metavar="RAD_S", dest="min_speed",
                   help="a joint's equation is used where it moves at least this fast (default 0.1 rad/s)")
    p.add_argument("--offsets", action="store_true", help="also fit a constant torque offset per joint")


def _twin_parser(sub) -> None:
    p = sub.add_parser("twin", help="re-run a log's controller on the identified plant and on the nominal one: the gap",
                       description=(
        "The sim-to-real gap: re-run the log's controller on the identified plant (--plant) and on the "
        "nominal emulator, and compare each with the log. Prints the report, writes DIR/twin.json and "
        "DIR/twin.png. Two sims of the log's length: seconds for a run of a minute; a bar on a terminal."))
    p.add_argument("log", metavar="LOG", help="the run to compare (.mcap)")
    p.add_argument("--plant", metavar="FILE", required=True, help="the identified plant (DIR/twin.yaml of identify)")
    p.add_argument("--out", metavar="DIR", help="output directory (default: beside the log, LOG-twin)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def _bench_parser(sub) -> None:
    p = sub.add_parser("bench", help="measure the loop against the transport's floor on this machine", description=(
        "Measure the loop on this machine against its floor (a stand-in in the daemon's place), in "
        "interleaved pairs at 100 Hz and 1 kHz, with the bridge on a fake HD library, and print every "
        "figure beside its target (--json FILE: all of them). A benchmark: reports, asserts nothing. "
        "About 7 minutes; --quick about a minute."))
    p.add_argument("--quick", action="store_true", help="short runs (about a minute in all)")
    p.add_argument("--soak", type=positive_seconds, metavar="MINUTES", help="also run the 100 Hz loop this long; adds memory growth")
    p.add_argument("--json", metavar="FILE", help="write every figure to FILE")
    p.add_argument("--profile", action="store_true",
                   help="only the 1 kHz loop with the daemon timing each stage of its cycles (omni-hil run --profile)")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", dest="overrides", help="override a config field (both rates)")


def _router_parser(sub) -> None:
    p = sub.add_parser("router", help="the Zenoh router with users, passwords and access control (security.enabled)",
                       description=(
        "The Zenoh router the daemon, the device side and ctl meet at when security.enabled: logins, "
        "access control by role (deny by default), optional TLS. Runs until SIGTERM; writes nothing. "
        "--print-config prints its Zenoh config (for zenohd -c) instead."))
    add_config_args(p)
    p.add_argument("--print-config", action="store_true", help="print the router's Zenoh config (JSON, for zenohd -c) and exit")
    p.add_argument("--audit", action="store_true",
                   help="log every access-control decision, denied ones with the user (verbose: every message)")


def _check_config_parser(sub) -> None:
    add_config_args(sub.add_parser("check-config", help="validate a config file and print it as resolved", description=(
        "Validate a config (the file, its extends and the --set overrides) and print the resolved tree as "
        "YAML; a bad one prints one line naming where the error came from and exits 2. Writes nothing.")))


def _conformance_parser(sub) -> None:
    add_config_args(sub.add_parser("conformance", help=(
        "play the controller against a running device side (emulator or bridge, no daemon): one row per clause of the contract"),
        description=(
        "Play the controller against a running device side (omni-emulator or omni-bridge; no daemon may "
        "serve it meanwhile), with zero torques only, and check it against the wire contract: one PASS or "
        "FAIL line per clause; exit 1 if any fails. Writes nothing. About 8 s at 100 Hz.")))


def cmd_check_config(args: argparse.Namespace) -> int:
    import yaml

    cfg = cli_args.config(args)
    print(yaml.safe_dump(cfg.model_dump(mode="json"), sort_keys=False), end="")
    return EXIT_OK


def cmd_router(args: argparse.Namespace) -> int:
    from omni_hil.tools import router

    cfg = cli_args.config(args)
    if args.print_config:
        print(router.zenohd_config_text(cfg))
        return EXIT_OK
    return router.run(cfg, audit=args.audit)


def cmd_conformance(args: argparse.Namespace) -> int:
    from omni_hil.tools import conformance
    from omni_hil.runtime.transport import TransportError

    cfg = cli_args.config(args)
    print(f"conformance of the device side {cfg.transport.device_id} at {cfg.loop.rate_hz:g} Hz "
          f"(zero torques only; no daemon may serve this device meanwhile)", flush=True)
    try:
        rows = conformance.run(cfg, lambda c: print(f"{'PASS' if c.ok else 'FAIL'}  {c.name} — {c.detail}", flush=True))
    except TransportError as exc:
        print(f"omni-hil conformance: {exc}", file=sys.stderr)
        return EXIT_FAIL
    failed = sum(not c.ok for c in rows)
    print(f"{len(rows) - failed} of {len(rows)} clauses pass" + (f"; {failed} FAIL" if failed else ""))
    return EXIT_OK if failed == 0 else EXIT_FAIL


def cmd_ctl(args: argparse.Namespace) -> int:
    from omni_hil.tools import ctl

    cfg = cli_args.config(args)
    try:
        reply = ctl.request(cfg, args.request, args.timeout)
    except ctl.NoDaemon as exc:
        print(f"omni-hil ctl: {exc}", file=sys.stderr)
        return EXIT_FAIL
    print(json.dumps(reply, indent=2, sort_keys=True))
    return EXIT_OK if reply.get("ok") else EXIT_FAIL


def cmd_demo(args: argparse.Namespace) -> int:
    from omni_hil.tools import demo

    rate = None if args.rate is None else {"loop.rate_hz": args.rate}
    cfg = cli_args.config(args, "emulator", rate, {"loop.rate_hz": f"--rate {args.rate:g}"} if rate else None)
    out = Path(args.out) if args.out else Path("out") / datetime.now().strftime("demo-%Y%m%d-%H%M%S")
    print(f"omni-hil demo: starting omni-emulator and omni-hil run on loopback (their output: {out}/emulator.log, "
          f"daemon.log)", flush=True)
    try:
        s = demo.run(cfg, args.duration, out, foxglove=args.foxglove,
                     plant_overrides=parse_overrides(args.plant_overrides),
                     plant_labels=override_labels(args.plant_overrides, "--plant-set"),
                     stop_on_fault=True, show_progress=True)
    except RuntimeError as exc:
        print(f"omni-hil demo: {exc} (logs in {out})", file=sys.stderr)
        return EXIT_FAIL
    print(f"omni-hil demo: emulator and daemon over Zenoh, {s['duration_s']:g} s running"
          + (" (fault times from the start of the run)" if s["faults"] else ""))
    print(format_table(demo.since_running(s)))
    print(format_timing(s))
    if any(f["reason"] == Fault.STALE_INPUT for f in s["faults"]):
        print(f"note: the largest gap between device samples was {s['max_sample_gap_ms']:.1f} ms, longer than "
              f"daemon.ride_through_s: see docs/timing.md, \"Timing on shared machines\"")
    print(f"wrote {out / 'summary.json'}")
    if s["faults"]:       # the run did not end as it should: say so in the exit code (README: exit codes)
        print(f"omni-hil demo: the run ended in FAULT ({s['faults'][-1]['reason']})", file=sys.stderr)
        return EXIT_FAIL
    return EXIT_OK


def cmd_replay(args: argparse.Namespace) -> int:
    from omni_hil.recording.logs import LogError, read_info
    from omni_hil.tools.replay import replay, replay_decisions

    log = Path(args.log)
    try:
        info = read_info(log)
        what_if = None
        if args.config or args.overrides:
            what_if = (cli_args.config(args) if args.config
                       else with_overrides(info.config, parse_overrides(args.overrides), override_labels(args.overrides)))
    except LogError as exc:
        print(f"omni-hil replay: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if info.defaults_filled:
        print(f"omni-hil replay: {info.defaults_note()}", file=sys.stderr)
    t0 = time.perf_counter()
    if what_if is None:
        r = replay(log)
        wall = time.perf_counter() - t0
        rate = r.cycles / wall if wall > 0 else float("inf")
        trunc = f" (truncated log: {info.end_note})" if r.info.truncated else ""
        if r.divergence is not None:
            print(f"omni-hil replay: {log}: {r.divergence}")
            return EXIT_FAIL
        d = replay_decisions(log, info)
        if d.divergence is not None:
            print(f"omni-hil replay: {log}: torques identical, {r.cycles} cycles; {d.divergence}")
            return EXIT_FAIL
        print(f"omni-hil replay: {log}: identical, {r.cycles} cycles, {rate:,.0f} cycles/s{trunc}")
        if d.skipped:
            print(f"omni-hil replay: {log}: the daemon's decisions not replayed: {d.skipped}")
        else:
            print(f"omni-hil replay: {log}: decisions identical, {d.inputs} inputs, {d.decisions} decisions")
        return EXIT_OK
    from omni_hil.recording.recorder import Recorder

    out = Path(args.out) if args.out else log.parent
    rec = Recorder(what_if, out, log.stem + "-whatif", "replay")
    try:
        r = replay(log, config=what_if, recorder=rec)
    finally:
        counters = rec.close()
    print(f"omni-hil replay: {r.cycles} cycles of {log} re-run open loop with the other config")
    print(f"wrote {counters['files'][0]}")
    return EXIT_OK


def cmd_analyze(args: argparse.Namespace) -> int:
    from omni_hil.tools.analyze import analyze
    from omni_hil.recording.logs import LogError, defaults_note

    log = Path(args.log)
    out = Path(args.out) if args.out else log.with_name(log.stem + "-analysis")
    try:
        m = analyze(log, out, show_progress=not args.no_progress)
    except LogError as exc:
        print(f"omni-hil analyze: {exc}", file=sys.stderr)
        return EXIT_USAGE
    if m["config_defaults_filled"]:
        print(f"omni-hil analyze: {defaults_note(m['software'], m['config_defaults_filled'])}", file=sys.stderr)
    print(f"omni-hil analyze: {log}" + (f" — TRUNCATED: {m['end_note']}; the log ends at "
                                         f"{m['log_ends_at_s']:.3f} s after its first cycle" if m["truncated"] else ""))
    print(format_table(m))
    if m["kind"] != "sim":
        print(format_timing(m))
    print(f"wrote {out / 'metrics.json'} and {len(m['figures'])} figures in {out}")
    for name, why in m.get("figures_not_drawn", {}).items():
        print(f"omni-hil analyze: no {name}: {why}")
    return EXIT_OK


def cmd_compare(args: argparse.Namespace) -> int:
    from omni_hil.tools import compare

    try:
        result = compare.compare([Path(r) for r in args.runs], Path(args.out) if args.out else None)
        if args.json:
            Path(args.json).write_text(compare.to_json(result), encoding="utf-8")
    except compare.CompareError as exc:
        print(f"omni-hil compare: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as exc:
        print(f"omni-hil compare: cannot write {exc.filename or args.out}: {exc.strerror or exc}", file=sys.stderr)
        return EXIT_USAGE
    print(compare.format_report(result))
    if args.json:
        print(f"wrote {args.json}")
    for f in result["figures"]:
        print(f"wrote {f}")
    return EXIT_OK


def cmd_robustness(args: argparse.Namespace) -> int:
    from omni_hil.tools.robustness import command
    from omni_hil.tools.robustness.sweep import Bounds

    cfg = cli_args.config(args, "emulator")
    if args.margin and (args.family or args.plants):
        print("omni-hil robustness: --margin searches the config's own plant; it takes no --family or --plants",
              file=sys.stderr)
        return EXIT_USAGE
    name, plants = ("", []) if args.margin else command.plants_of(cfg, args.family, Path(args.plants) if args.plants else None)
    out = _out_dir(args.out, "robustness")
    if out is None:
        return EXIT_USAGE
    jobs = args.jobs or command.default_jobs()
    bounds = Bounds(max_rms_m=args.max_rms_mm * 1e-3)
    config_name = args.config or "default"
    if args.margin:
        return command.run_margin(cfg, config_name, args.duration, jobs, out, bounds, not args.no_progress)
    return command.run_sweep(cfg, config_name, name, plants, args.duration, jobs, out, bounds, not args.no_progress)


def cmd_excite(args: argparse.Namespace) -> int:
    from omni_hil.config.loading import is_config_name
    from omni_hil.tools import excite

    cfg = cli_args.config(args)
    design = excite.Design(duration_s=args.duration, seed=args.seed)
    try:
        excite.check(cfg, design)
    except ValueError as exc:
        print(f"omni-hil excite: --duration {args.duration:g}: {exc}", file=sys.stderr)
        return EXIT_USAGE
    t0 = time.monotonic()
    with _search_progress(design) as update:
        ec, ev = excite.design(cfg, design, update)
    print(f"omni-hil excite: searched in {time.monotonic() - t0:.0f} s", file=sys.stderr, flush=True)
    print(f"omni-hil excite: {design.harmonics} harmonics of {design.base_frequency_hz:g} Hz over {ec.duration_s:g} s")
    print(f"  cond(Y)                 {ev['cond']:.1f}")
    print(f"  peak speeds             {', '.join(f'{v:.2f}' for v in ev['peak_speed_rad_s'])} rad/s")
    print(f"  peak torques (nominal)  {', '.join(f'{v * 1e3:.0f}' for v in ev['peak_torque_nm'])} mN·m")
    print(f"  joint range used        {', '.join(f'[{a:.2f}, {b:.2f}]' for a, b in zip(ev['q_min_rad'], ev['q_max_rad']))} rad")
    if not ev["within_limits"]:
        print(f"omni-hil excite: no design within the limits was found ({ev['over']}); nothing written", file=sys.stderr)
        return EXIT_FAIL
    given = args.config or "default"
    ref = f"{given}.yaml" if is_config_name(given) else str(Path(given).resolve())   # from wherever exc.yaml is
    out = Path(args.out)
    try:
        excite.write(out, ref, ec, ev, parse_overrides(args.overrides))
    except OSError as exc:
        print(f"omni-hil excite: cannot write {out}: {exc.strerror}", file=sys.stderr)
        return EXIT_USAGE
    print(f"wrote {out} (omni-hil run --config {out}, or sim --config {out} --duration {ec.duration_s:g})")
    return EXIT_OK


@contextlib.contextmanager
def _search_progress(design):
    """excite's search on stderr: a line at its start, then a bar on a terminal, else a
    line as each of its starts ends (a log shows it is alive, a few lines in all)."""
    from omni_hil.tools import progress

    print(f"omni-hil excite: searching for a {design.duration_s:g} s motion from {design.starts} random starts "
          f"(1 to 3 minutes for 60 s, in proportion to --duration)", file=sys.stderr, flush=True)
    t0 = time.monotonic()
    per = design.evaluations_per_start
    if progress.on_terminal():
        with progress.bar(True, design.starts * per, "searching") as update:
            yield lambda done, total: update(done)
        return

    said = [0]

    def line(done: int, total: int) -> None:
        starts_done = done // per
        if starts_done > said[0]:
            said[0] = starts_done
            print(f"omni-hil excite: start {starts_done} of {design.starts} done "
                  f"({time.monotonic() - t0:.0f} s)", file=sys.stderr, flush=True)
    yield line


def cmd_identify(args: argparse.Namespace) -> int:
    from omni_hil.control.metrics import json_safe
    from omni_hil.tools import identify

    out = _out_dir(args.out, "identify")
    if out is None:
        return EXIT_USAGE
    opts = identify.Options(cutoff_hz=args.cutoff_hz, min_speed_rad_s=args.min_speed, offsets=args.offsets)
    try:
        r = identify.identify([Path(p) for p in args.logs], [Path(p) for p in args.validate], opts)
    except identify.IdentifyError as exc:
        print(f"omni-hil identify: {exc}", file=sys.stderr)
        return EXIT_USAGE
    s = identify.summary(r)
    (out / "identification.json").write_text(json.dumps(json_safe(s), indent=2) + "\n", encoding="utf-8")
    print(f"omni-hil identify: {s['samples']} samples from {len(s['sources'])} log(s), cond(Y) {s['cond_Y']:.1f} "
          f"({s['conditioning'].split(':')[0]})")
    for name, v in s["parameters"].items():
        rel = v["relative_standard_error"]
        print(f"  {name:<10} {v['value']:>12.5g} {v['unit']:<10} ± {v['standard_error']:.2g}"
              + (f" ({rel * 100:.1f} %)" if rel is not None else ""))
    for what in ("fitting", "validation"):
        res = s[what]
        if res is not None:
            print(f"  {what + ' residual':<22} " + ", ".join(
                f"{a * 1e3:.2f} mN·m ({b * 100:.1f} %)" for a, b in zip(res["residual_rms_nm"], res["relative_error"])))
    print(f"  M(θ) positive definite  {s['mass_matrix_positive_definite']} (min eigenvalue "
          f"{s['mass_matrix_min_eigenvalue']:.3g} kg·m² over the fitted poses and the joint ranges)")
    print(f"wrote {out / 'identification.json'}")
    if r["twin"] is not None:
        identify.write_twin(r, out / "twin.yaml")
        print(f"wrote {out / 'twin.yaml'}")
    else:
        print(f"omni-hil identify: no twin.yaml: {r['no_twin_reason']}", file=sys.stderr)
    for f in identify.draw(r, out):
        print(f"wrote {f}")
    return EXIT_OK if r["twin"] is not None and s["mass_matrix_positive_definite"] else EXIT_FAIL


def cmd_twin(args: argparse.Namespace) -> int:
    from omni_hil.control.metrics import json_safe
    from omni_hil.tools import twin
    from omni_hil.tools import progress

    log = Path(args.log)
    out = _out_dir(args.out or str(log.with_name(log.stem + "-twin")), "twin")
    if out is None:
        return EXIT_USAGE
    try:
        twin.plant_sections(Path(args.plant))        # a bad plant file is refused before anything runs
        run = twin.logged_run(log)
        with progress.bar(not args.no_progress, 2 * len(run[1]), "re-running on the twin, then the nominal") as update:
            r = twin.compare(log, Path(args.plant), update, run)
    except twin.TwinError as exc:
        print(f"omni-hil twin: {exc}", file=sys.stderr)
        return EXIT_USAGE
    (out / "twin.json").write_text(json.dumps(json_safe(twin.body(r)), indent=2) + "\n", encoding="utf-8")
    print(f"omni-hil twin: {log}, {r['cycles']} cycles, on {args.plant} and on the log's own emulator")
    print(twin.format_report(r))
    print(f"wrote {out / 'twin.json'}")
    print(f"wrote {twin.draw(r, out)}")
    return EXIT_OK


def cmd_bench(args: argparse.Namespace) -> int:
    from omni_hil.tools import bench

    try:
        return bench.main_bench(args.quick, args.soak, Path(args.json) if args.json else None,
                                parse_overrides(args.overrides), with_profile=args.profile)
    except RuntimeError as exc:   # a loop that could not run: say why, in one line
        print(f"omni-hil bench: {exc}", file=sys.stderr)
        return EXIT_FAIL


COMMANDS = {**{c.NAME: c.main for c in commands.COMMANDS}, "ctl": cmd_ctl, "demo": cmd_demo, "replay": cmd_replay,
            "analyze": cmd_analyze, "compare": cmd_compare, "robustness": cmd_robustness, "excite": cmd_excite,
            "identify": cmd_identify, "twin": cmd_twin, "bench": cmd_bench, "router": cmd_router,
            "check-config": cmd_check_config, "conformance": cmd_conformance}


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except ConfigError as exc:   # cli_args.config, and past it: --set on a log (replay), bench, derived configs
        return cli_args.config_error(f"omni-hil {args.command}", exc)
    except SecurityError as exc:
        print(f"omni-hil {args.command}: {exc}", file=sys.stderr)
        return EXIT_USAGE


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
