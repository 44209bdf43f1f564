"""Attitude laws: the controller role and registry (:mod:`.controller`, re-exported here for
a controller of your own), the tracking differentiator, disturbance observers, FxTISMC, NDI,
FTDO-NTSMC."""

from hitl_bridge.autopilot.attitude.controller import (
    AttitudeController,
    AttitudeInput,
    ControllerConfig,
    known_controllers,
    make_controller,
    register_controller,
)

__all__ = ["AttitudeController", "AttitudeInput", "ControllerConfig", "known_controllers",
           "make_controller", "register_controller"]
