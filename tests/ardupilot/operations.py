"""What the ArduPilot operation and failsafe modules share: one booted ArduCopter SITL with
the pilot's link and a relay for the companion's link (`Rig`), the backend's truth log, and
the pilot's and the companion's steps (arming with a pilot's patience, the companion's I on
top, leaving to N, an RC loss through SITL's RC-failure simulation).
"""

from __future__ import annotations

import csv
import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path

from ardupilot_harness import REPO, ArduPilotSitl
from pilot_link import MAV_LANDED_STATE_ON_GROUND, REVERSE, STABILIZE, LinkCut, PilotLink

from bimppi_link.harness import Session
from bimppi_link.processes import free_udp_port

TUNED = REPO / "configs" / "tuned.yaml"
CLIMB_US = 1500  # RC3 in REVERSE: climbs inverted (1450 already holds it on the underside)
PUSH_US = 1650  # RC3 on the underside: presses it on; also what the companion's guard needs
DESCEND_US = 1300  # RC3 in REVERSE: a slow inverted descent
IDLE_US = 1000
RC_LOSS_S = 4.0
ROLL_TOLERANCE_DEG = 30.0  # "still level inverted" during an RC loss in REVERSE


@dataclass
class Rig:
    ap: ArduPilotSitl
    pilot: PilotLink
    link: LinkCut

    @property
    def companion_url(self) -> str:
        """A fresh port for each companion, chosen just before it starts: a port chosen at
        the module's start stays free only by luck for minutes (another process took one
        once: "cannot listen: address already in use")."""
        port = free_udp_port()
        self.link.companion = ("127.0.0.1", port)
        return f"udpin:127.0.0.1:{port}"


# --- the backend's truth ------------------------------------------------------------------
def truth_rows(truth: Path, since_t: float = 0.0) -> list[dict[str, str]]:
    with truth.open(newline="") as fh:
        rows = [r for r in csv.DictReader(fh) if r.get("pwm4")]  # complete rows only
    return [r for r in rows if float(r["t_s"]) >= since_t]


def truth_now(truth: Path) -> float:
    rows = truth_rows(truth)
    return float(rows[-1]["t_s"]) if rows else 0.0


def last_contact(truth: Path) -> str | None:
    rows = truth_rows(truth)
    return rows[-1]["contact"] if rows else None


def wait_contact(ap: ArduPilotSitl, contact: str, timeout: float) -> bool:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        ap.check_alive()
        if last_contact(ap.truth_log) == contact:
            return True
        time.sleep(0.1)
    return False


def roll_deg(r: dict[str, str]) -> float:
    return math.degrees(float(r["roll_rad"]))


def inverted_error_deg(r: dict[str, str]) -> float:
    return abs((roll_deg(r) % 360.0) - 180.0)


def rc_loss(rig: Rig, seconds: float) -> tuple[list[str], set[int], float]:
    """SIM_RC_FAIL 1 (no pulses) for `seconds`, then 0. Returns (texts meanwhile, modes
    seen meanwhile, truth time at the loss)."""
    since = time.monotonic()
    t0 = truth_now(rig.ap.truth_log)
    modes: set[int] = set()
    rig.pilot.set_param("SIM_RC_FAIL", 1)
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        if rig.pilot.seen.mode is not None:
            modes.add(rig.pilot.seen.mode)
        time.sleep(0.1)
    assert rig.pilot.wait_text("Radio Failsafe", 5.0, since), \
        f"no radio failsafe announced: {rig.pilot.texts(since)}"
    rig.pilot.set_param("SIM_RC_FAIL", 0)
    rig.ap.send_pilot_rc()  # the sticks as they were (SITL keeps them; send them anyway)
    return rig.pilot.texts(since), modes, t0


def arm(pilot: PilotLink, where: str, patience_s: float = 120.0) -> None:
    """Arm as a pilot does: a refused pre-arm check may clear, so try again for a while.
    Seen here: after a flight the compass check fails for some seconds, and after a half
    turn around the pipe (bottom -> top) the AHRS check "EKF3 Yaw inconsistent" starts at
    about 40 deg and takes about a minute to come down ("Wait or reboot")."""
    end = time.monotonic() + patience_s
    refusals: list[str] = []
    while True:
        ok, texts = pilot.arm()
        if ok:
            if refusals:
                print(f"\narmed {where} after {len(refusals)} refusal(s): {refusals}")
            return
        refusals += texts
        assert time.monotonic() < end, f"arming {where} refused: {refusals}"
        time.sleep(3.0)


def climb_onto_the_underside(rig: Rig) -> None:
    ap, pilot = rig.ap, rig.pilot
    assert pilot.set_mode(REVERSE), "REVERSE refused"
    arm(pilot, "in REVERSE on the floor")
    time.sleep(2.5)  # ARMING_DELAY_SEC: the motors start 2 s after arming
    ap.send_pilot_rc(CLIMB_US)
    assert wait_contact(ap, "air", 15.0), "did not lift off the floor"
    assert wait_contact(ap, "pipe", 15.0), "did not reach the pipe's underside"
    ap.send_pilot_rc(PUSH_US)
    time.sleep(2.0)
    assert last_contact(ap.truth_log) == "pipe", "bounced off the underside"


@contextmanager
def booted_rig(workdir: Path, scenario: str | None = None) -> Iterator[Rig]:
    """One ArduPilot boot with the backend at `scenario`'s start pose, the pilot's link up
    and the companion's relay; everything stopped afterwards."""
    ap = ArduPilotSitl(workdir, scenario=scenario)
    ap.start()
    link = LinkCut(ap.mav_port, free_udp_port())
    pilot = PilotLink(ap.gcs_url)
    try:
        pilot.start()
        yield Rig(ap, pilot, link)
    finally:
        pilot.close()
        link.close()
        ap.stop()


def leave_to_n_and_disarm(rig: Rig, s: Session) -> None:
    from bimppi_link.protocol import MAV_RESULT_ACCEPTED, Regime

    rig.ap.send_pilot_rc(IDLE_US)  # before N: in STABILIZE the stick is a climb again
    time.sleep(0.5)
    result, why = s.request_regime(Regime.N, timeout=s.wall(15))
    assert result == MAV_RESULT_ACCEPTED, why
    assert s.wait_regime(Regime.N, s.wall(10))
    # In I the vehicle was pressed on, not landed: STABILIZE's land detector finds the
    # landing on top within a second or two, and only then is a normal disarm accepted.
    landed = rig.pilot.wait(lambda x: x.landed_state == MAV_LANDED_STATE_ON_GROUND, 15.0)
    assert landed, f"no landing detected on top (landed_state {rig.pilot.seen.landed_state})"
    ok, texts = rig.pilot.arm(False)
    assert ok, f"disarm on top refused: {texts}"


def session(rig: Rig, out: Path) -> Session:
    """The companion (tuned) on the module's ArduPilot, through the link relay."""
    return Session(out, scenario=None, seed=3, speedup=rig.ap.speedup,
                   vehicle_config=str(TUNED), autopilot_url=rig.companion_url)


def into_inspect_on_top(rig: Rig, s: Session) -> None:
    """From STABILIZE on top: arm, the companion's I, the contact push, and the pilot's
    throttle at PUSH_US (the companion's collective guard reads RC3; from I to R the
    handover takes this push)."""
    from bimppi_link.protocol import MAV_RESULT_ACCEPTED, Regime

    assert s.wait_node_up(), s.node.tail()
    pilot = rig.pilot
    assert pilot.set_mode(STABILIZE) or pilot.seen.mode == STABILIZE
    arm(pilot, "in STABILIZE on top")
    result, why = s.request_regime(Regime.I, timeout=s.wall(30))
    assert result == MAV_RESULT_ACCEPTED, why
    assert s.gcs.wait_text("node", "contact push reached", s.wall(20)), s.node.tail()
    rig.ap.send_pilot_rc(PUSH_US)
    time.sleep(1.0)  # the push settles before a plan


def start_goto(s: Session, angle_deg: float, rate_deg_s: float) -> float:
    """The ground station's goto (the shorter way), accepted; returns when it was asked
    (time.monotonic), for waiting on its completion text."""
    from bimppi_link.protocol import MAV_CMD_PLAN_GOTO, MAV_RESULT_ACCEPTED

    since = time.monotonic()
    result, why = s.gcs.until_accepted(MAV_CMD_PLAN_GOTO, angle_deg, rate_deg_s, 0,
                                       timeout=s.wall(30))
    assert result == MAV_RESULT_ACCEPTED, why
    return since


def wait_goto_done(s: Session, since: float) -> None:
    assert s.gcs.wait_text("node", "PLAN: goto complete", s.wall(40), since), s.node.tail()


def fly_goto(s: Session, angle_deg: float, rate_deg_s: float = 20.0) -> None:
    wait_goto_done(s, start_goto(s, angle_deg, rate_deg_s))

