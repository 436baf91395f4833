# The default start, scripted: landed on top of the pipe, the pilot arms with the throttle
# down and waits for the companion. Once the companion has the vehicle in INSPECT, the pilot
# raises the throttle stick: that stick is the RC collective HOLD pushes with
# (hold_pwm(1650) = 1175 on every motor) if the stream is lost.
name: pipe-top
description: landed on the pipe top, armed, throttle down; RC collective set once in INSPECT
duration_s: 120
start: {where: pipe, phi_deg: 0, mode: STABILIZE, throttle: 1000}
steps:
  - {at: 1.0, arm: true, note: arm on the pipe}
  - {when_mode: INSPECT, rc: {throttle: 1650}, ramp_s: 0.5,
     note: "companion has INSPECT: RC collective up for HOLD"}
expect: {contact: pipe, roll_deg: 0, roll_tolerance_deg: 5, armed: true, mode: STABILIZE}
