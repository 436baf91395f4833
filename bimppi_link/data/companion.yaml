# Shipped defaults of the companion daemon (`bimppi link`). A --config file names only what
# it changes; CLI options override both. docs/companion.md explains each key.
link:
  autopilot_url: udpout:127.0.0.1:14551  # the autopilot / mavlink-router listens here
  gcs_url: null                # null: GCS commands arrive on the autopilot link (router)
  baud: 921600                 # serial links without a baud in the URL
  sysid: null                  # null: learn S from the autopilot's HEARTBEAT
  gcs_sysid: 255               # the only sysid whose commands are obeyed
  signing_key_file: null       # path to the signing key; null: signing off
  signing_timestamps_file: null  # null: signing-timestamps.json beside the state file
  heartbeat_timeout_s: 3.0     # s: no autopilot HEARTBEAT -> link lost, re-request on return
  silence_warning_s: 5.0       # s: no autopilot message -> warn what we are waiting for
  silence_repeat_s: 30.0       # s: and repeat that warning this often

streams:
  attitude_hz: 200             # Hz (50..400): one actuator frame per ATTITUDE sample
  rc_channels_hz: 10           # Hz
  servo_output_hz: 10          # Hz: SERVO_OUTPUT_RAW and the ACTUATOR_CONTROL_TARGET echo
  check_s: 2.0                 # s: a requested stream silent this long is requested again
  stale_ms: 50                 # ms: no attitude this long -> reported stale

autopilot:
  inspect_timeout_ms: 100      # ms: the autopilot's INSP_TMO_MS
  normal_mode: 0               # STABILIZE: the stock mode handed back to on leaving I to N

guards:
  landing_tolerance_deg: 15    # deg: roll within this of top/bottom = landed on the pipe
  end_tolerance_deg: 5         # deg: roll within this of the end angle = arrived
  static_rate_deg_s: 3         # deg/s: |roll rate| below this = static ...
  static_time_s: 0.5           # s: ... for this long
  mode_retry_s: 0.5            # s: resend DO_SET_MODE to the autopilot this often
  mode_timeout_s: 3.0          # s: give up waiting for the autopilot's mode change
  settle_timeout_s: 5.0        # s: reach the end angle this long after the reference did

angle:                         # the angle judged against the gyro (docs/companion.md)
  tolerance_deg: 5             # deg: allowed difference from the gyro's integral ...
  rate_error_deg_s: 30         # deg/s: ... plus this per second of interval ...
  max_interval_s: 0.2          # s: ... counted over at most this long

supervisor:                    # fault escalation (docs/companion.md, "The supervisor")
  abort_error_deg: 20          # deg: |e| above for abort_after_s -> the plan is aborted
  abort_after_s: 1.0
  stop_error_deg: 45           # deg: |e| above -> stream stopped on purpose (autopilot HOLD)
  window_s: 1.0                # s: window of the fractions below
  stop_saturation: 0.6         # torque clipped in this fraction of samples -> stop
  pause_miss: 0.75             # samples missed (or reordered) fraction -> pause ...
  abort_miss: 0.9              # ... -> abort
  late_fraction_of_timeout: 0.8  # one interval above this x INSP_TMO_MS -> pause
  integrity_s: 0.05            # s: angle disagreeing with the gyro this long -> stop
  echo_mismatches: 3           # echoed frames in a row unlike those sent -> stop
  recover_s: 1.0               # s: healthy this long -> a paused plan continues
  max_pause_s: 10              # s: paused this long in all -> the plan is aborted

delay:                         # loop-delay compensation (docs/companion.md)
  compensate: true             # predict over the delay measured from the echo
  motor_lag_s: 0.03            # s: the motors' time constant, predicted over too
  max_delay_s: 0.25            # s: a measured delay is clipped to this

payload:                       # what a job triggers at each stop (docs/jobs.md)
  kind: camera                 # camera (MAVLink camera component), relay or servo (autopilot)
  relay: 0                     # relay instance (kind relay)
  servo: 9                     # servo output (kind servo) ...
  pwm: 1900                    # us: ... set to this
  pulse_s: 0.0                 # s: the relay off again after this (0: left on)
  retry_s: 1.0                 # s: a command without its ACK sent again after this ...
  retries: 3                   # ... this many times
  timeout_s: 5.0               # s: no answer -> the stop is recorded 'no answer', job goes on

host:                          # the process on its host (docs/install.md): all off
  cpus: []                     # CPUs to run on, e.g. [3]; []: any
  realtime_priority: 0         # SCHED_FIFO 1..99 (below ArduPilot's); 0: as started
  lock_memory: false           # mlockall: no page fault in the loop

logs:
  dir: null                    # null: no files, stderr only
  tlog: true                   # .tlog of the autopilot link
  max_file_mb: 64              # MB: rotate above this
  min_free_mb: 200             # MB: delete our oldest logs below this free, then stop logging
  keep_files: 50               # files of each kind kept
  stats_log_period_s: 10       # s: loop statistics to stderr

vehicle_config: tuned          # the tuned controller (README); 'paper', or a path
controller: null               # null: the vehicle config's controller.kind
state_file: null               # null: <logs.dir>/state.json
