# Take off from the floor beside the pipe, fly over it and land on it (GUIDED), then the
# pilot switches to STABILIZE with the throttle down: armed, resting on the pipe, ready for
# the companion to ask for INSPECT.
name: floor-to-pipe
description: take off from the floor, fly to the pipe and land on its top
duration_s: 25
start: {where: floor, position: [0.0, -2.0, 0.0], yaw_deg: 0, mode: GUIDED}
steps:
  - {at: 1.0, arm: true, target: [0.0, -2.0, 2.0], note: take off}
  - {after: 5.0, target: [0.0, 0.0, 2.0], note: over the pipe}
  - {after: 5.0, target: [0.0, 0.0, 1.0], note: descend onto the pipe}
  - {when_contact: pipe, mode: STABILIZE, rc: {throttle: 1000}, note: "on the pipe, idle"}
# (the first touch may bounce: the descent thrust is still close to the weight)
expect: {contact: pipe, roll_deg: 0, roll_tolerance_deg: 5, armed: true, mode: STABILIZE}
