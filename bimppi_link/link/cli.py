"""`bimppi link`: run the companion daemon."""

from __future__ import annotations

import argparse
import logging
import signal
import sys
from pathlib import Path
from typing import Any

from .. import config as vehicle_config
from ..config import CONTROLLER_KINDS
from ..schema import CONFIG_ERROR_EXIT, ConfigError
from . import host


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "link", help="run the companion daemon (MAVLink node, mode manager, inspection loop)",
        description="The BiMPPI companion: talks to the autopilot, obeys the GCS, runs the "
                    "integral-SDRE inspection loop. Settings: shipped defaults < --config < "
                    "options.")
    p.add_argument("--config", metavar="YAML", help="companion settings file")
    p.add_argument("--autopilot", metavar="URL",
                   help="autopilot link: udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, "
                        "serial:/dev/X[:BAUD]")
    p.add_argument("--gcs", metavar="URL", help="separate GCS link (default: the autopilot's)")
    p.add_argument("--baud", type=int, help="serial baud when the URL has none")
    p.add_argument("--vehicle-config", metavar="YAML|NAME",
                   help="vehicle/controller configuration (default: shipped 'tuned'; "
                        "'paper' for the paper's weights)")
    p.add_argument("--controller", choices=CONTROLLER_KINDS, help="controller kind")
    p.add_argument("--attitude-hz", type=float, help="ATTITUDE rate to request (50..400)")
    p.add_argument("--log-dir", metavar="DIR", help="write sample/stats CSV and .tlog here")
    p.add_argument("--signing-key", metavar="FILE", help="GCS link signing key file")
    p.add_argument("--gcs-sysid", type=int, help="the only sysid obeyed (default 255)")
    p.add_argument("--sysid", type=int, help="expect this autopilot sysid (default: learn)")
    p.add_argument("--state-file", metavar="FILE", help="resume state (default <log-dir>)")
    p.add_argument("--duration", type=float, help=argparse.SUPPRESS)  # tests: stop after N s
    p.add_argument("-v", "--verbose", action="store_true")
    p.set_defaults(func=run)


def settings_from_args(args: argparse.Namespace) -> Any:
    from . import settings

    return settings.load(args.config, {
        "link.autopilot_url": args.autopilot,
        "link.gcs_url": args.gcs,
        "link.baud": args.baud,
        "link.signing_key_file": args.signing_key,
        "link.gcs_sysid": args.gcs_sysid,
        "link.sysid": args.sysid,
        "streams.attitude_hz": args.attitude_hz,
        "logs.dir": args.log_dir,
        "vehicle_config": args.vehicle_config,
        "controller": args.controller,
        "state_file": args.state_file,
    })


def configuration_origin(settings_file: str | None, vehicle: str | None) -> str:
    """Where the companion's settings and the vehicle configuration came from, in words."""
    settings = f"settings {Path(settings_file).resolve()} over the shipped defaults" \
        if settings_file else "shipped settings (bimppi_link/data/companion.yaml)"
    name = vehicle or "paper"
    where = f"shipped bimppi_link/data/{vehicle_config.SHIPPED[name]}" \
        if name in vehicle_config.SHIPPED else str(Path(name).resolve())
    return f"{settings}; vehicle configuration {Path(name).stem} ({where})"


def run(args: argparse.Namespace) -> int:
    from .logs import setup_stderr_logging

    stop_logging = setup_stderr_logging(args.verbose, off_thread=True)
    try:
        return _run(args)
    finally:
        stop_logging()  # what the logging thread still holds goes out


def _run(args: argparse.Namespace) -> int:
    from .node import Node

    companion = settings_from_args(args)
    cfg = vehicle_config.load(companion.vehicle_config)
    log = logging.getLogger("bimppi.link")
    log.info("configuration: %s", configuration_origin(args.config, companion.vehicle_config))
    h = companion.host
    try:
        placed = host.configure(h.cpus, h.realtime_priority, h.lock_memory)
    except ConfigError as exc:
        print(f"bimppi link: {exc}", file=sys.stderr)
        return CONFIG_ERROR_EXIT
    for what in placed.applied:
        log.info("host: %s", what)
    for warning in placed.refused:
        log.warning("host: %s", warning)
    try:
        node = Node(companion, cfg)
    except OSError as exc:
        print(f"bimppi link: {exc}", file=sys.stderr)  # LinkError: names the link
        return 1
    except ValueError as exc:
        print(f"bimppi link: {exc}", file=sys.stderr)
        return CONFIG_ERROR_EXIT

    def on_signal(_signum: int, _frame: Any) -> None:
        node.stop()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    try:
        node.run(args.duration)
    finally:
        node.close()
    return 0
