# Example companion settings for the vehicle (install as /etc/bimppi/companion.yaml).
# Only what differs from the shipped defaults (bimppi_link/data/companion.yaml) is needed;
# docs/companion.md lists every key.
link:
  autopilot_url: udpout:127.0.0.1:14551     # mavlink-router's companion endpoint
  # autopilot_url: serial:/dev/serial0:921600  # or straight to the autopilot's UART
  gcs_url: udpin:0.0.0.0:14552               # a signed GCS link of its own
  gcs_sysid: 255
  signing_key_file: /etc/bimppi/signing.key  # 32 raw bytes, 64 hex digits or a passphrase

streams:
  attitude_hz: 200

autopilot:
  normal_mode: 0                # STABILIZE after an inspection that ends on top

logs:
  dir: /var/log/bimppi
  max_file_mb: 64
  min_free_mb: 500

vehicle_config: /etc/bimppi/vehicle.yaml    # e.g. a copy of configs/tuned.yaml
