# After an inspection (back on top of the pipe in N): take off, fly clear of the pipe and
# land on the floor; LAND disarms after touchdown.
name: pipe-to-floor
description: take off from the pipe top and land on the floor
duration_s: 25
start: {where: pipe, phi_deg: 0, armed: true, mode: STABILIZE, throttle: 1000}
steps:
  - {at: 1.0, mode: GUIDED, target: [0.0, 0.0, 2.0], note: take off from the pipe}
  - {after: 4.0, target: [0.0, -2.0, 2.0], note: clear of the pipe}
  - {after: 5.0, mode: LAND, note: land}
expect: {contact: floor, roll_deg: 0, roll_tolerance_deg: 5, armed: false, mode: LAND,
         captures: 0}
