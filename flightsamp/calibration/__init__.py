"""Calibration of tubes from flown logs: controller gains (``gains``); uncertainty sources (``sources``), each flight's
sensitivities (``flights``), the range fit (``ranges``), its cross-validation (``crossval``) and the calibrated model
with its ranges file (``model``)."""
