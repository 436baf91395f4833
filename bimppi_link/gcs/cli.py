"""`bimppi gcs ...`: the ground station on a plain command line (docs/gcs.md).

Thin: argument parsing and printing; the work is in commands, status, report, keys.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path
from typing import Any

from ..protocol import DEFAULT_GCS_SYSID, INSPECTION_PLANS, PLAN_NAMES
from .commands import (
    ESTIMATE_ACTIONS,
    JOB_ACTIONS,
    ArgumentError,
    Command,
    ExitCode,
    abort_command,
    arm_command,
    disarm_command,
    estimate_command,
    goto_command,
    home_command,
    job_command,
    mode_command,
    parse_direction,
    parse_plan_kind,
    parse_rate,
    parse_regime,
    plan_command,
)
from .keys import SigningKeyError, keygen, load_key

DEFAULT_URL = "udpout:127.0.0.1:14550"


def _err(message: str) -> None:
    print(f"bimppi gcs: {message}", file=sys.stderr)


def _sysid(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer 1..255, got {text!r}") from None
    if not 1 <= value <= 255:
        raise argparse.ArgumentTypeError(f"must be 1..255, got {value}")
    return value


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"must be > 0, got {text!r}")
    return value


def _connection_options(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("connection")
    g.add_argument("--url", default=os.environ.get("BIMPPI_GCS_URL", DEFAULT_URL),
                   help="MAVLink URL of the companion's GCS port (default %(default)s; "
                        "env BIMPPI_GCS_URL)")
    g.add_argument("--telemetry-url", action="append", default=[], metavar="URL",
                   help="extra read-only link merged into the view (e.g. the autopilot's "
                        "telemetry port when the companion does not forward it); repeatable")
    g.add_argument("--sysid", type=_sysid, default=DEFAULT_GCS_SYSID,
                   help="this ground station's MAVLink sysid (default %(default)s); the "
                        "companion obeys only its configured GCS sysid")
    g.add_argument("--target-system", type=_sysid, default=None,
                   help="vehicle sysid S (default: learned from the companion's HEARTBEAT)")
    g.add_argument("--signing-key", metavar="FILE", default=None,
                   help="sign everything sent with this 32-byte key file")
    g.add_argument("--wait", type=_positive, default=5.0, metavar="S",
                   help="how long to wait for the companion's HEARTBEAT (default %(default)s)")


def register(subparsers: Any) -> None:
    p = subparsers.add_parser("gcs", help="ground station: status, commands, watch, report",
                              description="BiMPPI ground station (see docs/gcs.md)")
    sub = p.add_subparsers(dest="gcs_command", metavar="GCS_COMMAND")
    sub.required = True

    s = sub.add_parser("status", help="live status screen (or one snapshot with --once)")
    _connection_options(s)
    s.add_argument("--once", action="store_true", help="print one snapshot and exit")
    s.add_argument("--duration", type=_positive, default=2.0, metavar="S",
                   help="with --once: listen this long before printing (default %(default)s)")
    s.add_argument("--plain", action="store_true",
                   help="no ANSI screen redraw: print a snapshot every --period seconds")
    s.add_argument("--period", type=_positive, default=0.5, metavar="S",
                   help="refresh period (default %(default)s)")
    s.set_defaults(func=cmd_status)

    m = sub.add_parser("mode", help="ask the companion for regime N, R or I")
    m.add_argument("regime", metavar="N|R|I")
    _connection_options(m)
    _ack_options(m)
    m.set_defaults(func=cmd_mode)

    i = sub.add_parser("inspect", help="start an inspection plan")
    i.add_argument("plan", metavar="|".join(PLAN_NAMES[k] for k in INSPECTION_PLANS))
    i.add_argument("--rate", required=True, metavar="DEG_S",
                   help="roll rate, deg/s (> 0, at most the companion's configured maximum)")
    i.add_argument("--direction", default="+1", metavar="+1|-1",
                   help="rotation direction (default +1)")
    _connection_options(i)
    _ack_options(i)
    i.set_defaults(func=cmd_inspect)

    g = sub.add_parser("goto", help="roll to an angle on the pipe from wherever it is "
                                    "(0 top, 180 bottom)")
    g.add_argument("angle", metavar="ANGLE_DEG")
    g.add_argument("--rate", required=True, metavar="DEG_S", help="roll rate, deg/s")
    g.add_argument("--direction", default="shortest", metavar="+1|-1|shortest",
                   help="rotation direction (default: the shorter way)")
    _connection_options(g)
    _ack_options(g)
    g.set_defaults(func=cmd_goto)

    h = sub.add_parser("home", help="roll back to the top or the bottom, the shorter way, "
                                    "from any angle (also after a stop)")
    h.add_argument("where", metavar="top|bottom")
    h.add_argument("--rate", required=True, metavar="DEG_S", help="roll rate, deg/s")
    _connection_options(h)
    _ack_options(h)
    h.set_defaults(func=cmd_home)

    a = sub.add_parser("abort", help="abort the plan: hold the current angle")
    _connection_options(a)
    _ack_options(a)
    a.set_defaults(func=cmd_abort)

    for verb, what in (("arm", "arm the autopilot (--force: skip its pre-arm checks)"),
                       ("disarm", "disarm the autopilot; refused by it in flight unless "
                                  "--force (the motors stop at once)")):
        d = sub.add_parser(verb, help=what, description=what + ". Sent to the autopilot "
                           "(compid 1): --url must reach it (its GCS port, a router)")
        d.add_argument("--force", action="store_true",
                       help="send ArduPilot's force value (21196) in param2")
        _connection_options(d)
        _ack_options(d)
        d.set_defaults(func=cmd_arm if verb == "arm" else cmd_disarm)

    j = sub.add_parser("job", help="inspection jobs: load FILE, start, pause, resume, abort, "
                                   "status (docs/jobs.md)")
    jobs = j.add_subparsers(dest="job_action", metavar="ACTION")
    jobs.required = True
    jl = jobs.add_parser("load", help="check a job file and upload it to the companion "
                                      "(the MAVLink mission protocol); it checks it again")
    jl.add_argument("file", metavar="FILE")
    _connection_options(jl)
    jl.set_defaults(func=cmd_job_load)
    for action, what in zip(JOB_ACTIONS, ("fly the loaded job", "pause the job: hold where "
                                          "it is", "resume a paused job",
                                          "abort the job: hold where it is"), strict=True):
        ja = jobs.add_parser(action, help=what)
        _connection_options(ja)
        _ack_options(ja)
        ja.set_defaults(func=cmd_job_control)
    js = jobs.add_parser("status", help="the job's state, stops done, angle covered and "
                                        "the companion's job reports")
    _connection_options(js)
    js.add_argument("--duration", type=_positive, default=2.0, metavar="S",
                    help="listen this long before printing (default %(default)s)")
    js.set_defaults(func=cmd_job_status)

    e = sub.add_parser("estimate", help="the on-line identification's learned load: reset "
                                        "(after a payload or pipe change; docs/gcs.md)")
    e.add_argument("estimate_action", choices=ESTIMATE_ACTIONS, metavar="reset")
    _connection_options(e)
    _ack_options(e)
    e.set_defaults(func=cmd_estimate)

    w = sub.add_parser("watch", help="live roll vs reference (plot, or terminal view)")
    _connection_options(w)
    w.add_argument("--terminal", action="store_true",
                   help="terminal view even if a display and matplotlib are available")
    w.add_argument("--samples", type=int, default=None, metavar="N",
                   help="stop after N terminal lines")
    w.add_argument("--duration", type=_positive, default=None, metavar="S",
                   help="stop after S seconds")
    w.add_argument("--hz", type=_positive, default=5.0, help="terminal lines per second")
    w.add_argument("--window", type=_positive, default=30.0, metavar="S",
                   help="plot window (default %(default)s s)")
    w.set_defaults(func=cmd_watch)

    r = sub.add_parser("report", help="metrics and Figs. 10/11 from the companion's CSV log")
    r.add_argument("log", metavar="LOG", help="the companion's per-sample CSV log")
    r.add_argument("--tlog", metavar="FILE", default=None,
                   help="the companion's .tlog (default: the link-*.tlog written with LOG, "
                        "or LOG.tlog, if present)")
    r.add_argument("--out", metavar="DIR", default=None,
                   help="folder for the figures and metrics.json (default: LOG-report/)")
    r.add_argument("--json", action="store_true", help="print the metrics as JSON")
    r.add_argument("--no-plots", action="store_true",
                   help="metrics only (with --job, its tables without the figure)")
    r.add_argument("--job", metavar="FILE", default=None,
                   help="the job file flown: adds its coverage polar plot and stop tables "
                        "(coverage.png, coverage.csv, coverage.md; docs/jobs.md)")
    r.add_argument("--stops", metavar="CSV", default=None,
                   help=f"with --job: the companion's stop records (default: {STOPS_FILE} "
                        "in LOG's folder, where the companion writes them)")
    r.add_argument("--config", metavar="FILE", default=None,
                   help="vehicle configuration, to label PWM outputs by paper motor "
                        "(default: the shipped paper vehicle)")
    r.set_defaults(func=cmd_report)

    k = sub.add_parser("keygen", help="write a new 32-byte signing key file (mode 0600)")
    k.add_argument("file", metavar="FILE")
    k.add_argument("--force", action="store_true", help="replace an existing file")
    k.set_defaults(func=cmd_keygen)

    x = sub.add_parser("mavproxy-shim",
                       help="install `module load bimppi` into MAVProxy's module folder")
    x.add_argument("--dir", default=None, help="folder to write mavproxy_bimppi.py into "
                                               "(default: MAVProxy.modules' folder)")
    x.add_argument("--print", dest="print_only", action="store_true",
                   help="print the shim instead of writing it")
    x.set_defaults(func=cmd_mavproxy_shim)


def _ack_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--timeout", type=_positive, default=3.0, metavar="S",
                   help="how long to wait for the COMMAND_ACK (default %(default)s)")


# --- shells ---------------------------------------------------------------------------------
def _open(args: argparse.Namespace) -> Any:
    from .connection import GcsConnection

    key = load_key(args.signing_key) if args.signing_key else None
    conn = GcsConnection(args.url, args.sysid, key, telemetry_urls=args.telemetry_url)
    conn.target_sysid = args.target_system
    return conn


def _opened(args: argparse.Namespace) -> Any:
    """The connection, or the exit code of why it cannot be opened (said on stderr)."""
    try:
        return _open(args)
    except SigningKeyError as exc:
        _err(str(exc))
        return ExitCode.USAGE
    except OSError as exc:  # a link that cannot be opened (the message names it)
        _err(str(exc))
        return ExitCode.ERROR


def _send(args: argparse.Namespace, build: Any) -> int:
    try:
        command: Command = build()
    except ArgumentError as exc:
        _err(str(exc))
        return ExitCode.USAGE
    conn = _opened(args)
    if isinstance(conn, ExitCode):
        return conn
    with conn:
        if conn.wait_companion(args.wait, compid=command.target_compid) is None:
            _err(f"no HEARTBEAT from the {command.target_name} (compid "
                 f"{command.target_compid}) on {args.url} within {args.wait:g} s")
            return ExitCode.NO_COMPANION
        verdict = conn.run_command(command, args.timeout)
    print(verdict.summary,
          file=sys.stdout if verdict.exit_code == ExitCode.ACCEPTED else sys.stderr)
    return verdict.exit_code


def cmd_mode(args: argparse.Namespace) -> int:
    return _send(args, lambda: mode_command(parse_regime(args.regime)))


def cmd_inspect(args: argparse.Namespace) -> int:
    return _send(args, lambda: plan_command(parse_plan_kind(args.plan), parse_rate(args.rate),
                                            parse_direction(args.direction)))


def cmd_goto(args: argparse.Namespace) -> int:
    return _send(args, lambda: goto_command(args.angle, args.rate, args.direction))


def cmd_home(args: argparse.Namespace) -> int:
    return _send(args, lambda: home_command(args.where, args.rate))


def cmd_abort(args: argparse.Namespace) -> int:
    return _send(args, abort_command)


def cmd_job_control(args: argparse.Namespace) -> int:
    return _send(args, lambda: job_command(args.job_action))


def cmd_estimate(args: argparse.Namespace) -> int:
    return _send(args, lambda: estimate_command(args.estimate_action))


def cmd_job_load(args: argparse.Namespace) -> int:
    from .. import job as job_file
    from ..schema import ConfigError

    try:
        job = job_file.load(args.file)
    except ConfigError as exc:
        _err(f"job {args.file}: {exc}")
        return ExitCode.USAGE
    conn = _opened(args)
    if isinstance(conn, ExitCode):
        return conn
    with conn:
        if conn.wait_companion(args.wait) is None:
            _err(f"no HEARTBEAT from the companion on {args.url} within {args.wait:g} s")
            return ExitCode.NO_COMPANION
        verdict = conn.run_upload(job)
    print(verdict.summary,
          file=sys.stdout if verdict.exit_code == ExitCode.ACCEPTED else sys.stderr)
    return verdict.exit_code


def cmd_job_status(args: argparse.Namespace) -> int:
    from .status import StatusModel, job_lines

    conn = _opened(args)
    if isinstance(conn, ExitCode):
        return conn
    model = StatusModel(args.target_system)
    with conn:
        end = conn.clock() + args.duration
        while (left := end - conn.clock()) > 0:
            msg = conn.recv(left)
            if msg is not None:
                model.feed(msg, conn.clock())
    if model.status.companion_last_hb is None:
        _err(f"no HEARTBEAT from the companion on {args.url} within {args.duration:g} s")
        return ExitCode.NO_COMPANION
    print("\n".join(job_lines(model.status)))
    return ExitCode.ACCEPTED


def cmd_arm(args: argparse.Namespace) -> int:
    return _send(args, lambda: arm_command(args.force))


def cmd_disarm(args: argparse.Namespace) -> int:
    return _send(args, lambda: disarm_command(args.force))


def cmd_status(args: argparse.Namespace) -> int:
    from .status import StatusModel, format_status

    try:
        conn = _open(args)
    except SigningKeyError as exc:
        _err(str(exc))
        return ExitCode.USAGE
    except OSError as exc:  # a link that cannot be opened (the message names it)
        _err(str(exc))
        return ExitCode.ERROR
    model = StatusModel(args.target_system)
    ansi = not args.plain and sys.stdout.isatty()
    with conn:
        start = conn.clock()
        next_draw = start + (args.duration if args.once else 0.0)
        while True:
            msg = conn.recv(max(0.0, next_draw - conn.clock()))
            if msg is not None:
                model.feed(msg, conn.clock())
            now = conn.clock()
            if now < next_draw:
                continue
            model.status.gcs_inputs = conn.input_counts()
            lines = format_status(model, now)
            if args.once:
                print("\n".join(lines))
                heard = model.status.companion_last_hb or model.status.ap_last_hb
                return ExitCode.ACCEPTED if heard is not None else ExitCode.NO_COMPANION
            if ansi:
                sys.stdout.write("\x1b[H\x1b[2J" + "\n".join(lines) + "\n")
            else:
                sys.stdout.write("\n".join(lines) + "\n\n")
            sys.stdout.flush()
            next_draw = now + args.period


def cmd_watch(args: argparse.Namespace) -> int:
    from . import watch

    if args.samples is not None and args.samples <= 0:
        _err(f"--samples: must be > 0, got {args.samples}")
        return ExitCode.USAGE
    try:
        conn = _open(args)
    except SigningKeyError as exc:
        _err(str(exc))
        return ExitCode.USAGE
    except OSError as exc:  # a link that cannot be opened (the message names it)
        _err(str(exc))
        return ExitCode.ERROR
    with conn:
        if not args.terminal and watch.can_plot():
            return watch.plot_live(conn, args.target_system, args.window, args.duration)
        return watch.terminal(conn, args.target_system, sys.stdout, samples=args.samples,
                              duration=args.duration, hz=args.hz)


def cmd_report(args: argparse.Namespace) -> int:
    from ..sim.plots import PlotUnavailableError, require_matplotlib
    from .report import (
        LogError,
        compute_metrics,
        metrics_table,
        read_csv,
        read_tlog,
        render_table,
        tlog_beside,
        to_json_ready,
    )

    log = Path(args.log)
    try:
        samples = read_csv(log)
        tlog_path = Path(args.tlog) if args.tlog else tlog_beside(log)
        tlog = read_tlog(tlog_path) if tlog_path is not None else None
    except LogError as exc:
        _err(str(exc))
        return ExitCode.ERROR
    metrics = compute_metrics(samples, tlog)
    out_dir = Path(args.out) if args.out else log.with_name(log.stem + "-report")
    figures: list[str] = []
    warnings: list[str] = []
    if not args.no_plots:
        from .plots import write_figures

        try:
            figures = [str(p) for p in write_figures(samples, out_dir,
                                                     _motor_outputs(args.config))]
        except PlotUnavailableError as exc:
            warnings.append(f"no figures: {exc}")
    coverage: list[str] = []
    if args.job:
        figure = not args.no_plots
        if figure:
            try:
                require_matplotlib()
            except PlotUnavailableError as exc:
                warnings.append(f"no coverage figure: {exc}")
                figure = False
        try:
            coverage = _job_coverage(args, log, samples, out_dir, figure)
        except JobReportError as exc:
            _err(str(exc))
            return ExitCode.ERROR
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = to_json_ready(metrics, {"log": str(log), "tlog_path": str(tlog_path) if tlog else None,
                                  "figures": figures, "coverage": coverage})
    (out_dir / "metrics.json").write_text(json.dumps(doc, indent=2) + "\n", encoding="utf-8")
    for w in warnings:
        _err(w)
    if args.json:
        print(json.dumps(doc, indent=2))
    else:
        print(render_table(metrics_table(metrics)))
        for f in figures:
            print(f"figure: {f}")
        for f in coverage:
            print(f"coverage: {f}")
        print(f"metrics: {out_dir / 'metrics.json'}")
    return ExitCode.ACCEPTED


STOPS_FILE = "coverage.csv"  # the companion's stop records, in its log folder


class JobReportError(ValueError):
    """--job or --stops cannot be read; the message names the file and why."""


def _job_coverage(args: argparse.Namespace, log: Path, samples: Any, out_dir: Path,
                  figure: bool) -> list[str]:
    """The job's coverage files from its file, the stop records and the logged angle of
    the inspection rows (the job is flown in I)."""
    from ..schema import ConfigError
    from .coverage import CoverageDataError
    from .coverage_plot import job_report
    from .report import inspect_mask

    stops = Path(args.stops) if args.stops else log.with_name(STOPS_FILE)
    if not stops.is_file():
        raise JobReportError(f"--stops: no stop records at {stops} (the companion writes "
                             f"{STOPS_FILE} into its log folder while it flies a job)")
    phi = samples["phi_rad"][inspect_mask(samples)]
    try:
        return [str(p) for p in job_report(out_dir, args.job, stops, phi, figure=figure)]
    except ConfigError as exc:
        raise JobReportError(f"--job {args.job}: {exc}") from None
    except (CoverageDataError, OSError) as exc:
        raise JobReportError(f"--stops: {exc}") from None


def _motor_outputs(config: str | None) -> tuple[int, ...] | None:
    from .. import config as cfg

    loaded = cfg.load(config)  # ConfigError is reported by bimppi's main
    return tuple(m.output for m in loaded.vehicle.motors)


def cmd_keygen(args: argparse.Namespace) -> int:
    try:
        path = keygen(args.file, force=args.force)
    except SigningKeyError as exc:
        _err(str(exc))
        return ExitCode.ERROR
    print(f"wrote a {32}-byte signing key to {path} (mode 0600); give the same file to the "
          "companion, and keep it out of version control")
    return ExitCode.ACCEPTED


SHIM = '''"""MAVProxy shim: `module load bimppi` loads the BiMPPI ground-station module."""
from bimppi_link.gcs.mavproxy_bimppi import *  # noqa: F401,F403
from bimppi_link.gcs.mavproxy_bimppi import init  # noqa: F401
'''


def cmd_mavproxy_shim(args: argparse.Namespace) -> int:
    if args.print_only:
        sys.stdout.write(SHIM)
        return ExitCode.ACCEPTED
    if args.dir:
        folder = Path(args.dir)
    else:
        try:
            import MAVProxy.modules as modules
        except ModuleNotFoundError:
            _err("MAVProxy is not installed (pip install 'bimppi-link[mavproxy]')")
            return ExitCode.ERROR
        folder = Path(modules.__file__).parent
    target = folder / "mavproxy_bimppi.py"
    try:
        target.write_text(SHIM, encoding="utf-8")
    except OSError as exc:
        _err(f"cannot write {target}: {exc.strerror}")
        return ExitCode.ERROR
    print(f"wrote {target}; in MAVProxy: module load bimppi")
    return ExitCode.ACCEPTED


def main(argv: list[str] | None = None) -> int:
    """`python -m bimppi_link.gcs.cli` without the rest of `bimppi`."""
    parser = argparse.ArgumentParser(prog="bimppi")
    register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(["gcs", *(argv if argv is not None else sys.argv[1:])])
    return int(args.func(args))


if __name__ == "__main__":
    sys.exit(main())
