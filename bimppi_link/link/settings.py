"""Companion settings: YAML -> validated, frozen objects (errors name the dotted key).

Shipped defaults live in bimppi_link/data/companion.yaml; a user file (``--config``) names
only what it changes and is merged on top; CLI options override both. The vehicle and
controller come from the vehicle configuration (bimppi_link.config), not from here.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import yaml

from .. import schema
from ..angle import AngleCheck
from ..config import CONTROLLER_KINDS
from ..protocol import ATTITUDE_RATE_HZ_RANGE, COMPANION_COMPID
from ..schema import ConfigError, also, each, field, in_range, one_of
from ..supervisor import Limits


def _url(value: str) -> str | None:
    from .mav import parse_url  # local: keeps this module importable without pymavlink

    try:
        parse_url(value)
    except ValueError as exc:
        return str(exc)
    return None


def _sysid(value: int) -> str | None:
    return None if 1 <= value <= 254 else f"must be in [1, 254], got {value!r}"


def _stock_mode(value: int) -> str | None:
    from ..protocol import CopterMode

    if value in (CopterMode.REVERSE, CopterMode.INSPECT) or not 0 <= value < 50:
        return f"must be a stock Copter mode number (0..49), got {value!r}"
    return None


@dataclass(frozen=True)
class LinkSettings:
    autopilot_url: str = field(check=_url, doc="MAVLink URL of the autopilot link")
    gcs_url: str | None = field(default=None, check=_url,
                                doc="separate GCS link; null = GCS traffic on the autopilot link")
    baud: int = field(default=921600, check=in_range(1200, 12_000_000),
                      doc="serial baud when the URL has none")
    sysid: int | None = field(default=None, check=in_range(1, 254),
                              doc="expect this autopilot sysid; null = learn it from HEARTBEAT")
    gcs_sysid: int = field(default=255, check=in_range(1, 255),
                           doc="the only sysid whose commands are obeyed")
    signing_key_file: str | None = field(default=None,
                                         doc="file with the 32-byte key (raw, hex, or "
                                             "passphrase hashed with SHA-256), mode 0600; "
                                             "null = off")
    signing_timestamps_file: str | None = field(
        default=None, doc="newest signing timestamps, kept across restarts (replay "
                          "protection); null = signing-timestamps.json beside the state file")
    heartbeat_timeout_s: float = field(default=3.0, check=in_range(0.5, 60.0),
                                       doc="s wall: no autopilot HEARTBEAT -> link lost")
    silence_warning_s: float = field(default=5.0, check=in_range(0.5, 600.0),
                                     doc="s wall: no autopilot message -> warn what we "
                                         "wait for")
    silence_repeat_s: float = field(default=30.0, check=in_range(1.0, 3600.0),
                                    doc="s wall: repeat that warning this often")
    stall_log_ms: float | None = field(default=20.0, check=in_range(0.1, 10_000.0),
                                       doc="ms wall: log each ATTITUDE sample whose answer "
                                           "took longer, with what took it (GC, the frame "
                                           "send, the sample log, off the CPU); null = off")


@dataclass(frozen=True)
class StreamSettings:
    attitude_hz: float = field(default=200.0, check=in_range(*ATTITUDE_RATE_HZ_RANGE),
                               doc="Hz: ATTITUDE rate, one actuator frame per sample")
    rc_channels_hz: float = field(default=10.0, check=in_range(0.5, 50.0), doc="Hz")
    servo_output_hz: float = field(default=10.0, check=in_range(0.5, 50.0),
                                   doc="Hz: SERVO_OUTPUT_RAW and the actuator echo")
    check_s: float = field(default=2.0, check=in_range(0.5, 60.0),
                           doc="s wall: a requested stream silent this long is re-requested")
    stale_ms: float = field(default=50.0, check=in_range(5.0, 1000.0),
                            doc="ms wall: no attitude this long -> stale, reported")
    catch_up_samples: int = field(default=4, check=in_range(0, 100),
                                  doc="queued ATTITUDE samples older than the newest that "
                                      "still get their own frame, in order, after a late "
                                      "wake-up (the contract: a frame per sample); older "
                                      "ones only feed the angle tracker, counted as "
                                      "skipped")
    catch_up_budget: float = field(default=0.25, check=in_range(0.0, 1000.0),
                                   doc="share of one sample period those older samples' "
                                       "compute may take at the compute time measured "
                                       "lately (a node short of CPU answers only the "
                                       "newest)")


@dataclass(frozen=True)
class AutopilotSettings:
    inspect_timeout_ms: float = field(default=100.0, check=in_range(10.0, 10_000.0),
                                      doc="ms: the autopilot's INSP_TMO_MS (HOLD after it)")
    normal_mode: int = field(default=0, check=also(in_range(0, 49), _stock_mode),
                             doc="stock mode to hand back to when leaving I toward N")


@dataclass(frozen=True)
class GuardSettings:
    landing_tolerance_deg: float = field(default=15.0, check=in_range(0.0, 45.0, open_low=True),
                                         doc="deg: roll this close to top/bottom = on the pipe")
    end_tolerance_deg: float = field(default=5.0, check=in_range(0.0, 45.0, open_low=True),
                                     doc="deg: roll this close to the end angle = arrived")
    static_rate_deg_s: float = field(default=3.0, check=in_range(0.1, 30.0),
                                     doc="deg/s: |roll rate| below this counts as static")
    static_time_s: float = field(default=0.5, check=in_range(0.0, 10.0),
                                 doc="s: static for this long before a transition")
    mode_retry_s: float = field(default=0.5, check=in_range(0.05, 10.0),
                                doc="s: resend DO_SET_MODE to the autopilot this often")
    mode_timeout_s: float = field(default=3.0, check=in_range(0.5, 60.0),
                                  doc="s: give up waiting for the autopilot's mode")
    settle_timeout_s: float = field(default=5.0, check=in_range(0.5, 600.0),
                                    doc="s: time to reach the end angle after the ramp ends")


@dataclass(frozen=True)
class AngleSettings:
    """The angle tracker's consistency check against the gyro (bimppi_link/angle.py).
    Defaults: companion.yaml only."""

    tolerance_deg: float = field(check=in_range(0.5, 30.0),
                                 doc="deg: a sample may differ this much from the gyro's "
                                     "integral over its interval")
    rate_error_deg_s: float = field(check=in_range(0.0, 180.0),
                                    doc="deg/s: plus this per second of interval")
    max_interval_s: float = field(check=in_range(0.0, 1.0, open_low=True),
                                  doc="s: ... counted over at most this interval")


@dataclass(frozen=True)
class SupervisorSettings:
    """Fault thresholds and the escalation (bimppi_link/supervisor.py, docs/companion.md).
    Defaults: companion.yaml only."""

    abort_error_deg: float = field(check=in_range(1.0, 90.0),
                                   doc="deg: |e| above this for abort_after_s aborts it")
    abort_after_s: float = field(check=in_range(0.0, 30.0),
                                 doc="s: see abort_error_deg")
    stop_error_deg: float = field(check=in_range(5.0, 180.0),
                                  doc="deg: |e| above this stops the stream (autopilot HOLD)")
    window_s: float = field(check=in_range(0.1, 10.0),
                            doc="s: the window of the saturation and missed fractions")
    stop_saturation: float = field(check=in_range(0.05, 1.0),
                                   doc="fraction of samples with the torque clipped that "
                                       "stops the stream")
    pause_miss: float = field(check=in_range(0.01, 1.0),
                              doc="fraction of samples missed that pauses the plan")
    abort_miss: float = field(check=in_range(0.01, 1.0),
                              doc="fraction of samples missed that aborts it")
    late_fraction_of_timeout: float = field(check=in_range(0.1, 1.0),
                                            doc="an interval between samples above this "
                                                "fraction of INSP_TMO_MS pauses the plan")
    integrity_s: float = field(check=in_range(0.005, 1.0),
                               doc="s: the angle disagreeing with the gyro this long stops "
                                   "the stream")
    echo_mismatches: int = field(check=in_range(1, 100),
                                 doc="echoed frames in a row that differ from those sent, "
                                     "which stops the stream")
    recover_s: float = field(check=in_range(0.1, 30.0),
                             doc="s: healthy this long, a paused plan continues")
    max_pause_s: float = field(check=in_range(1.0, 600.0),
                               doc="s: paused this long in all, the plan is aborted")


@dataclass(frozen=True)
class DelaySettings:
    """Loop-delay compensation (bimppi_link/delay.py, docs/companion.md)."""

    compensate: bool = field(default=True, doc="predict the state over the measured loop "
                                               "delay (and the motors' lag) before control")
    motor_lag_s: float = field(default=0.03, check=in_range(0.0, 0.2),
                               doc="s: the motors' time constant, predicted over as well")
    max_delay_s: float = field(default=0.25, check=in_range(0.0, 1.0),
                               doc="s: a measured delay is clipped to this")


PAYLOAD_KINDS = ("camera", "relay", "servo")


@dataclass(frozen=True)
class PayloadSettings:
    """What a job triggers at each dwell stop (docs/jobs.md): a MAVLink camera, or a relay
    or a servo output of the autopilot."""

    kind: str = field(default="camera", check=one_of(*PAYLOAD_KINDS),
                      doc="camera: MAV_CMD_IMAGE_START_CAPTURE to the camera component; "
                          "relay: MAV_CMD_DO_SET_RELAY, servo: MAV_CMD_DO_SET_SERVO, to the "
                          "autopilot")
    relay: int = field(default=0, check=in_range(0, 15), doc="relay instance (kind relay)")
    servo: int = field(default=9, check=in_range(1, 32), doc="servo output (kind servo)")
    pwm: int = field(default=1900, check=in_range(1000, 2000), doc="us, the servo's pulse "
                                                                    "(kind servo)")
    pulse_s: float = field(default=0.0, check=in_range(0.0, 60.0),
                           doc="s wall: the relay is switched off again after this (0: "
                               "left on)")
    retry_s: float = field(default=1.0, check=in_range(0.05, 10.0),
                           doc="s wall: a command without its COMMAND_ACK is sent again after "
                               "this")
    retries: int = field(default=3, check=in_range(0, 10),
                         doc="times it is sent again (its confirmation counting up)")
    timeout_s: float = field(default=5.0, check=in_range(0.1, 120.0),
                             doc="s: no answer this long after the trigger, the stop is "
                                 "recorded as 'no answer' and the job goes on")


@dataclass(frozen=True)
class HostSettings:
    """The process on its host (link/host.py, docs/install.md): all off by default."""

    cpus: tuple[int, ...] = field(default=(), check=each(in_range(0, 1023)),
                                  doc="CPUs the companion runs on (e.g. [3]: a core ArduPilot "
                                      "does not use); empty: any")
    realtime_priority: int = field(default=0, check=in_range(0, 99),
                                   doc="SCHED_FIFO priority 1..99 (below ArduPilot's threads "
                                       "on a shared core); 0: as started (the systemd unit "
                                       "starts it at FIFO 20)")
    lock_memory: bool = field(default=False, doc="lock the process's memory in RAM "
                                                 "(mlockall): no page fault in the loop")


@dataclass(frozen=True)
class LogSettings:
    dir: str | None = field(default=None, doc="log directory; null = no files (stderr only)")
    tlog: bool = field(default=True, doc="write a .tlog of the autopilot link")
    max_file_mb: float = field(default=64.0, check=in_range(0.001, 100_000.0),
                               doc="MB: rotate files above this")
    min_free_mb: float = field(default=200.0, check=in_range(0.0, 1_000_000.0),
                               doc="MB: delete the oldest logs (then stop) below this free")
    keep_files: int = field(default=50, check=in_range(1, 100000),
                            doc="files of each kind kept after rotation")
    stats_log_period_s: float = field(default=10.0, check=in_range(0.1, 3600.0),
                                      doc="s: loop statistics to stderr this often")


@dataclass(frozen=True)
class CompanionSettings:
    link: LinkSettings = field()
    streams: StreamSettings = field(default_factory=StreamSettings)
    autopilot: AutopilotSettings = field(default_factory=AutopilotSettings)
    guards: GuardSettings = field(default_factory=GuardSettings)
    # Their defaults are companion.yaml's, written nowhere else (nor in AngleCheck, Limits).
    angle: AngleSettings = field(default_factory=lambda: _shipped(AngleSettings, "angle"))
    supervisor: SupervisorSettings = field(
        default_factory=lambda: _shipped(SupervisorSettings, "supervisor"))
    delay: DelaySettings = field(default_factory=DelaySettings)
    payload: PayloadSettings = field(default_factory=PayloadSettings)
    host: HostSettings = field(default_factory=HostSettings)
    logs: LogSettings = field(default_factory=LogSettings)
    vehicle_config: str | None = field(default="tuned",
                                       doc="vehicle/controller config (path or shipped name; "
                                           "null: the paper's)")
    controller: str | None = field(default=None, check=one_of(*CONTROLLER_KINDS),
                                   doc="controller kind; null = the vehicle config's")
    state_file: str | None = field(default=None,
                                   doc="plan state for resume after restart; null = "
                                       "<logs.dir>/state.json (none without a log dir)")

    @property
    def compid(self) -> int:
        return COMPANION_COMPID

    def angle_check(self) -> AngleCheck:
        a = self.angle
        return AngleCheck(math.radians(a.tolerance_deg), math.radians(a.rate_error_deg_s),
                          a.max_interval_s)

    def supervisor_limits(self, hold_gap_s: float, tracking_bound_deg: float) -> Limits:
        """The supervisor's thresholds; a plan's tracking bound (where it pauses) belongs to
        the controller's configuration (inspection.tracking_bound_deg), not to these."""
        s = self.supervisor
        return Limits(pause_error=math.radians(tracking_bound_deg),
                      abort_error=math.radians(s.abort_error_deg),
                      abort_after_s=s.abort_after_s,
                      stop_error=math.radians(s.stop_error_deg), window_s=s.window_s,
                      stop_saturation=s.stop_saturation, pause_miss=s.pause_miss,
                      abort_miss=s.abort_miss,
                      late_interval_s=s.late_fraction_of_timeout * hold_gap_s,
                      integrity_s=s.integrity_s, echo_mismatches=s.echo_mismatches,
                      recover_s=s.recover_s, max_pause_s=s.max_pause_s)

    def resolved_state_file(self) -> Path | None:
        if self.state_file:
            return Path(self.state_file)
        if self.logs.dir:
            return Path(self.logs.dir) / "state.json"
        return None

    def resolved_signing_timestamps_file(self) -> Path | None:
        if self.link.signing_timestamps_file:
            return Path(self.link.signing_timestamps_file)
        state = self.resolved_state_file()
        return None if state is None else state.parent / "signing-timestamps.json"

    def validate(self) -> None:
        if self.link.signing_key_file and self.resolved_signing_timestamps_file() is None:
            # Without it, a command captured before a restart could be replayed after it.
            raise ConfigError("link.signing_timestamps_file",
                              "signing needs a file that keeps its timestamps across restarts: "
                              "set this, state_file or logs.dir")


def shipped_text() -> str:
    return resources.files("bimppi_link.data").joinpath("companion.yaml").read_text("utf-8")


def _shipped(cls: type, key: str) -> Any:
    """Section `key` of the shipped companion.yaml, as `cls`."""
    return schema.build(cls, (yaml.safe_load(shipped_text()) or {})[key], key)


def load(path: str | Path | None = None, overrides: dict[str, Any] | None = None
         ) -> CompanionSettings:
    """Shipped defaults, then `path` merged on top, then `overrides` (dotted keys)."""
    data: dict[str, Any] = yaml.safe_load(shipped_text()) or {}
    if path is not None:
        user = schema.load_yaml(path)
        if user is None:
            user = {}
        if not isinstance(user, dict):
            raise ConfigError("", f"{path}: the top level must be a mapping")
        data = schema.deep_merge(data, user)
    for dotted, value in (overrides or {}).items():
        if value is None:
            continue
        node = data
        *parents, leaf = dotted.split(".")
        for key in parents:
            node = node.setdefault(key, {})
        node[leaf] = value
    return schema.build(CompanionSettings, data)


def replace(settings: Any, **changes: Any) -> Any:
    return dataclasses.replace(settings, **changes)


def finite(value: float) -> bool:
    return math.isfinite(value)
