# The start of a bottom->top inspection: resting inverted on the top landing gear right
# under the pipe, the pilot arms in REVERSE and climbs until the bottom landing gear meets
# the pipe's underside, then holds the push with the RC collective (> m g).
name: bottom-top-start
description: take off inverted in REVERSE and reach the pipe's underside
duration_s: 14
start: {where: floor, position: [0.0, 0.0, 0.0], inverted: true, mode: REVERSE}
steps:
  - {at: 1.0, arm: true, note: arm in REVERSE}
  - {after: 2.5, rc: {throttle: 1540}, note: "climb (ArduCopter spins the motors 2 s after arming)"}
  - {after: 0.8, rc: {throttle: 1490}, note: coast up}
  - {when_contact: pipe, rc: {throttle: 1620}, note: "on the underside: push > m g"}
# (the first touch may bounce once: the pilot raises the push a loop after seeing contact)
expect: {contact: pipe, roll_deg: 180, roll_tolerance_deg: 5, armed: true, mode: REVERSE}
