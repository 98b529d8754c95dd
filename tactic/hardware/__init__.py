"""The hardware stack (the paper's C5): the tactile skin's driver, its board simulator and
force calibration, exoskeleton teleoperation, and the robot bridge.

- :mod:`~tactic.hardware.packets`: the boards' versioned UDP packet;
- :mod:`~tactic.hardware.wiring`: board channels -> taxels (``data/kinova22_wiring.json``);
- :mod:`~tactic.hardware.driver`: :class:`SkinDriver` (receive, tare, calibrate, filter,
  100 Hz frames) with :mod:`~tactic.hardware.tare`, :mod:`~tactic.hardware.filters`,
  :mod:`~tactic.hardware.watchdog` and :mod:`~tactic.hardware.calibration`;
- :mod:`~tactic.hardware.simulator`: :class:`BoardSimulator`, the boards on loopback;
- :mod:`~tactic.hardware.transport`: frames -> the observation TensorDict of the simulator;
  :mod:`~tactic.hardware.ros2`: the optional ROS 2 bridge;
- :mod:`~tactic.hardware.exo`: the Dynamixel exoskeleton, pairing, safety, recording;
- :mod:`~tactic.hardware.robot`: :class:`RobotInterface`, :class:`MujocoRobot`,
  :class:`KinovaRobot` (Kortex, optional); :mod:`~tactic.hardware.loop`: ``tactic run``.

See docs/hardware.md.
"""

from __future__ import annotations

from tactic.hardware.calibration import Calibration, fit_calibration, load_calibration
from tactic.hardware.driver import DriverConfig, SkinDriver, SkinFrame, SkinStatus
from tactic.hardware.filters import FilterConfig, MedianLowPass
from tactic.hardware.packets import Packet, decode, encode
from tactic.hardware.simulator import BoardSimulator, ForceTrace, SimConfig, synthetic_trace
from tactic.hardware.tare import TareConfig, TareResult, tare_window
from tactic.hardware.watchdog import Fault, FaultKind, Watchdog, WatchdogConfig
from tactic.hardware.wiring import Wiring, load_wiring

__all__ = [
    "BoardSimulator",
    "Calibration",
    "DriverConfig",
    "Fault",
    "FaultKind",
    "FilterConfig",
    "ForceTrace",
    "MedianLowPass",
    "Packet",
    "SimConfig",
    "SkinDriver",
    "SkinFrame",
    "SkinStatus",
    "TareConfig",
    "TareResult",
    "Watchdog",
    "WatchdogConfig",
    "Wiring",
    "decode",
    "encode",
    "fit_calibration",
    "load_calibration",
    "load_wiring",
    "synthetic_trace",
    "tare_window",
]
