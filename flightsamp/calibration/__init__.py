"""Calibration of tubes from flown logs: controller gains (``gains``) and uncertainty ranges (``ranges``)."""
