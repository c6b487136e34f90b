"""Calibration: campaigns of repeated protocols, their GUM uncertainty and decisions, the certificate
and the calibrated rig file (see docs/decisions/0009-calibration-uncertainty.md)."""

# a campaign folder's own record (calibration.run writes it first, `calibrate --resume` reads it), named here
# where `show` can read it without importing the campaign runner
STATE_FILE = "campaign.json"
