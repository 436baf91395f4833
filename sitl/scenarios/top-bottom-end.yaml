# The end of a top->bottom inspection: the vehicle is under the pipe (roll 180 deg) in
# REVERSE, pushing up against it with the RC collective. The pilot lowers the throttle
# below hover, so the push no longer carries the weight: it leaves the pipe inverted,
# REVERSE keeps roll at 180 deg, and it lands on the floor on its top landing gear.
name: top-bottom-end
description: leave the pipe inverted in REVERSE and land on the floor on the top gear
duration_s: 12
start: {where: pipe, phi_deg: 180, armed: true, mode: REVERSE, throttle: 1620}
steps:
  - {at: 2.0, rc: {throttle: 1450}, note: "push below m g: leave the pipe"}
  - {when_contact: air, after: 0.5, rc: {throttle: 1485}, note: coast down}
  - {when_contact: floor, rc: {throttle: 1000}, note: "on the floor, throttle down"}
  - {after: 1.0, arm: false, note: disarm}
expect: {contact: floor, roll_deg: 180, roll_tolerance_deg: 5, armed: false, mode: REVERSE,
         captures: 0}
