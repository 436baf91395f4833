# The tuned controller ships inside the package as the configuration named 'tuned'
# (bimppi_link/data/tuned.yaml: weights, procedure and figures there and in docs/tuning.md).
# This file is the same configuration by path, for commands that take a file:
#   bimppi sim track --config configs/tuned.yaml     (or --config tuned)
extends: tuned
