"""MAVProxy module `bimppi`: the ground-station commands inside MAVProxy, plus a status line.

Load it with either

    module load bimppi_link.gcs.mavproxy_bimppi      (works as soon as bimppi-link is installed)
    module load bimppi                               (after `bimppi gcs mavproxy-shim`)

Commands (same words and checks as `bimppi gcs`):

    bimppi status                       full status screen, once
    bimppi mode N|R|I
    bimppi inspect full|top-bottom|bottom-top --rate DEG_S [--direction +1|-1]
    bimppi goto ANGLE_DEG --rate DEG_S [--direction +1|-1|shortest]
    bimppi home top|bottom --rate DEG_S
    bimppi abort
    bimppi job load FILE                check a job file and upload it to the companion
    bimppi job start|pause|resume|abort the loaded job, as `bimppi gcs job ...`
    bimppi job status                   the job's state, stops done, angle covered
    bimppi arm [force]                  to the autopilot (compid 1), as `bimppi gcs arm`
    bimppi disarm [force]               refused by the autopilot in flight unless force
    bimppi signing FILE                 sign everything sent on every link with this key
    bimppi report LOG [--out DIR]       the flight report (metrics table; figures to DIR)
    bimppi set [NAME [VALUE]]           settings: timeout, statusperiod, verbose

Commands go to (S, 191) as COMMAND_LONG from (MAVProxy's source_system, 190), on the link
the companion's HEARTBEAT is heard on (arm/disarm: the autopilot's, (S, 1)); with several
`--master` links, on one of them only. The answer
is printed when the companion's COMMAND_ACK arrives (`bimppi: mode I: ACCEPTED`), or after
`timeout` seconds. MAVProxy itself is imported only here, never by the rest of bimppi_link.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from MAVProxy.modules.lib import mp_module, mp_settings

from ..job import JobFile
from ..link.signing import SignatureChecker
from ..protocol import AUTOPILOT_COMPID, COMPANION_COMPID, GCS_COMPID
from ..schema import ConfigError
from .commands import ArgumentError, Command, ExitCode, command_from_words
from .job_upload import UploadTracker, job_label, send
from .keys import SigningKeyError, load_key
from .status import StatusModel, format_status, job_lines, status_line
from .tracker import AckTracker

USAGE = ("usage: bimppi <status|mode N|R|I|inspect PLAN --rate DEG_S [--direction +1|-1]|"
         "goto ANGLE_DEG --rate DEG_S [--direction +1|-1|shortest]|home top|bottom --rate "
         "DEG_S|abort|job load FILE|start|pause|resume|abort|status|estimate reset|"
         "arm [force]|"
         "disarm [force]|signing FILE|report LOG [--out DIR]|"
         "set [NAME [VALUE]]>")
PREFIX = "bimppi:"


@dataclass(frozen=True)
class JobUpload:
    """A queued `job load`: named and addressed like a Command for the queue."""

    job: JobFile
    target_compid: int = COMPANION_COMPID
    target_name: str = "companion"

    @property
    def label(self) -> str:
        return job_label(self.job)
NO_COMPANION_EXTRA_S = 5.0  # a queued command waits timeout + this for a companion


class BimppiModule(mp_module.MPModule):
    def __init__(self, mpstate: Any) -> None:
        # multi_vehicle: MAVProxy passes other components' HEARTBEATs (the companion's,
        # compid 191) only to modules that say so; we filter on the vehicle sysid ourselves.
        super().__init__(mpstate, "bimppi", "BiMPPI pipe-inspection ground station",
                         public=True, multi_vehicle=True)
        self.bimppi_settings = mp_settings.MPSettings([
            ("timeout", float, 3.0),  # s to wait for the COMMAND_ACK
            ("statusperiod", float, 0.0),  # s between printed status lines; 0 = off
            ("verbose", bool, False),
        ])
        self.model = StatusModel()
        # queued, with the time asked: commands and job uploads, in the order asked
        self.pending: list[tuple[Command | JobUpload, float]] = []
        self.active: AckTracker | None = None  # the one command in flight
        self.upload: UploadTracker | None = None  # the one job upload in flight
        self.upload_link: Any | None = None
        self.signing_on = False  # then only signed answers from the companion count
        self.last_status_print = 0.0
        self.last_console = 0.0
        self.verdicts: list[Any] = []  # every finished command, newest last (for scripts)
        self.add_command("bimppi", self.cmd_bimppi, "BiMPPI ground station",
                         ["status", "mode <N|R|I>", "inspect <full|top-bottom|bottom-top>",
                          "goto", "home <top|bottom>", "abort", "arm", "disarm",
                          "job <load|start|pause|resume|abort|status>", "estimate <reset>",
                          "signing (FILENAME)",
                          "report (FILENAME)", "set (BIMPPISETTING)"])

    # -- commands --------------------------------------------------------------------------
    def cmd_bimppi(self, args: list[str]) -> None:
        if not args or args[0] in ("help", "-h", "--help"):
            print(USAGE)
            return
        verb = args[0].lower()
        if verb == "status":
            print("\n".join(format_status(self.model, time.monotonic())))
        elif verb == "set":
            self.bimppi_settings.command(args[1:])
        elif verb == "signing":
            self.cmd_signing(args[1:])
        elif verb == "report":
            self.cmd_report(args[1:])
        elif verb == "job" and args[1:2] == ["load"]:
            self.cmd_job_load(args[2:])
        elif verb == "job" and args[1:2] == ["status"]:
            print("\n".join(job_lines(self.model.status)))
        else:
            try:
                command = command_from_words(args)
            except ArgumentError as exc:
                print(f"{PREFIX} {exc}")
                return
            self.submit(command)

    def submit(self, command: Command | JobUpload) -> None:
        """Queue a command. One is in flight at a time: COMMAND_ACK names only the command
        id, so two DO_SET_MODEs in flight could not be told apart."""
        now = time.monotonic()
        if not self._heard(command):
            print(f"{PREFIX} {command.label}: waiting for the {command.target_name}'s "
                  "HEARTBEAT")
        self.pending.append((command, now))
        self._pump(now)

    def _heard(self, command: Command | JobUpload) -> bool:
        """Has the component the command is for (companion, or autopilot) been heard?"""
        st = self.model.status
        last = st.ap_last_hb if command.target_compid == AUTOPILOT_COMPID \
            else st.companion_last_hb
        return last is not None

    def _pump(self, now: float) -> None:
        st = self.model.status
        while self.active is None and self.upload is None and self.pending \
                and self._heard(self.pending[0][0]) and st.sysid is not None:
            command, _queued = self.pending.pop(0)
            if isinstance(command, JobUpload):
                self._start_upload(command.job, st.sysid, now)
            else:
                self.send(command, st.sysid, now)
        for command, queued in list(self.pending):
            if not self._heard(command) and \
                    now - queued > self.bimppi_settings.timeout + NO_COMPANION_EXTRA_S:
                self.pending.remove((command, queued))
                self._report(command.label, ExitCode.NO_COMPANION,
                             f"{command.label}: no HEARTBEAT from the "
                             f"{command.target_name} (compid {command.target_compid})")

    def link_to(self, target: int, compid: int) -> Any | None:
        """The link the component (target, compid) was heard on.

        MAVProxy's `self.master` is the selected link (link 1 unless it failed), not the
        link a component is on: with `--master` twice (the autopilot on one, the companion
        on the other) a command sent there never reached the companion. MAVProxy records
        which links carry which (sysid, compid) in vehicle_link_map; the first live link
        carrying the component is used, and only one, so a command is not sent twice.
        """
        mpstate = self.mpstate
        links = mpstate.mav_master
        carrying = [n for n, seen in sorted(getattr(mpstate, "vehicle_link_map", {}).items())
                    if (target, compid) in seen and n < len(links)]
        for n in carrying:
            if not getattr(links[n], "linkerror", False):
                return links[n]
        return links[carrying[0]] if carrying else self.master

    @staticmethod
    @contextlib.contextmanager
    def _as_gcs(mav: Any) -> Iterator[Any]:
        """MAVProxy speaks as (source_system, source_component=230); the contract's GCS
        component is 190. Same encoder (so signing and sequence numbers still apply)."""
        saved = mav.srcComponent
        mav.srcComponent = GCS_COMPID
        try:
            yield mav
        finally:
            mav.srcComponent = saved

    def send(self, command: Command, target: int, now: float) -> None:
        master = self.link_to(target, command.target_compid)
        if master is None:
            print(f"{PREFIX} no link")
            return
        mav = master.mav
        with self._as_gcs(mav):
            mav.command_long_send(target, command.target_compid, command.command, 0,
                                  *command.params)
        if self.bimppi_settings.verbose:
            print(f"{PREFIX} sent {command.label} to {target}:{command.target_compid}")
        self.active = AckTracker(command, target, mav.srcSystem, now,
                                 self.bimppi_settings.timeout, require_signed=self.signing_on)

    def cmd_job_load(self, args: list[str]) -> None:
        """Check the file, then queue its upload to the companion like a command (so a
        `job start` after it goes once the companion has answered the upload)."""
        from .. import job as job_file

        if len(args) != 1:
            print(f"{PREFIX} usage: bimppi job load FILE")
            return
        try:
            job = job_file.load(args[0])
        except ConfigError as exc:
            print(f"{PREFIX} job {args[0]}: {exc}")
            return
        self.submit(JobUpload(job))

    def _start_upload(self, job: JobFile, target: int, now: float) -> None:
        master = self.link_to(target, COMPANION_COMPID)
        if master is None:
            print(f"{PREFIX} no link")
            return
        self.upload_link = master
        self.upload = UploadTracker(job, target, master.mav.srcSystem,
                                    require_signed=self.signing_on)
        self._send_upload(self.upload.start(now))

    def _send_upload(self, out: list[Any]) -> None:
        if out and self.upload is not None and self.upload_link is not None:
            with self._as_gcs(self.upload_link.mav) as mav:
                send(mav, self.upload.target_sysid, out)

    def cmd_signing(self, args: list[str]) -> None:
        if len(args) != 1:
            print(f"{PREFIX} usage: bimppi signing FILE")
            return
        try:
            key = load_key(args[0])
        except SigningKeyError as exc:
            print(f"{PREFIX} {exc}")
            return
        for link in self.mpstate.mav_master:  # a check a forgery cannot poison (signing.py)
            SignatureChecker(key).install(link)
        self.signing_on = True
        print(f"{PREFIX} signing on ({len(self.mpstate.mav_master)} link(s))")

    def cmd_report(self, args: list[str]) -> None:
        from pathlib import Path

        from .report import LogError, compute_metrics, metrics_table, read_csv, render_table

        if not args:
            print(f"{PREFIX} usage: bimppi report LOG [--out DIR]")
            return
        try:
            samples = read_csv(args[0])
        except LogError as exc:
            print(f"{PREFIX} {exc}")
            return
        print(render_table(metrics_table(compute_metrics(samples))))
        if "--out" in args[1:] and args.index("--out") + 1 < len(args):
            from .plots import PlotUnavailableError, write_figures

            try:
                for p in write_figures(samples, Path(args[args.index("--out") + 1])):
                    print(f"figure: {p}")
            except PlotUnavailableError as exc:
                print(f"{PREFIX} {exc}")

    # -- MAVProxy hooks --------------------------------------------------------------------
    def mavlink_packet(self, m: Any) -> None:
        now = time.monotonic()
        wanted = self.settings.target_system
        if wanted and m.get_srcSystem() != wanted:
            return
        self.model.feed(m, now)
        if self.active is not None:
            self.active.feed(m, now)
        if self.upload is not None:
            self._send_upload(self.upload.feed(m, now))
        self._finish(now)

    def idle_task(self) -> None:
        now = time.monotonic()
        if self.active is not None:
            self.active.poll(now)
        if self.upload is not None:
            self._send_upload(self.upload.poll(now))
        self._finish(now)
        if now - self.last_console >= 0.5:
            self.last_console = now
            self.console.set_status("bimppi", status_line(self.model, now), row=6)
        period = self.bimppi_settings.statusperiod
        if period > 0 and now - self.last_status_print >= period:
            self.last_status_print = now
            print(status_line(self.model, now))

    def _finish(self, now: float) -> None:
        if self.active is not None and self.active.verdict is not None:
            done, self.active = self.active, None
            self._report(done.command.label, done.verdict.exit_code, done.verdict.summary)
        if self.upload is not None and self.upload.verdict is not None:
            finished, self.upload = self.upload, None
            self._report(finished.label, finished.verdict.exit_code,
                         finished.verdict.summary)
        self._pump(now)

    def _report(self, label: str, code: ExitCode, summary: str) -> None:
        self.verdicts.append((label, code, summary))
        print(f"{PREFIX} {summary}")

    def unload(self) -> None:
        self.remove_command("bimppi")
        super().unload()


def init(mpstate: Any) -> BimppiModule:
    """MAVProxy's module factory."""
    return BimppiModule(mpstate)

