"""The BiMPPI SITL vehicle: physics, estimator and an emulation of the patched ArduCopter
that speaks the MAVLink contract (docs/sitl.md). Imports bimppi_link cores; never imported
by them.
"""
