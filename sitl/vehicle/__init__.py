"""The mock vehicle, built from one service per MAVLink protocol and a firmware profile.

- :mod:`~sitl.vehicle.mock`: :class:`MockVehicle`, the socket, the worker and the routing.
- Services: :mod:`~sitl.vehicle.heartbeat` (heartbeat and modes),
  :mod:`~sitl.vehicle.position` (setpoints, arming, takeoff, landing, the copter),
  :mod:`~sitl.vehicle.gimbal` (manager and device), :mod:`~sitl.vehicle.camera`,
  :mod:`~sitl.vehicle.params`, :mod:`~sitl.vehicle.telemetry` (state messages and
  streams), :mod:`~sitl.vehicle.commands` (COMMAND_LONG/INT routing and acks).
- :mod:`~sitl.vehicle.profiles`: what each firmware (ArduPilot, PX4) does differently.
- Shared: :mod:`~sitl.vehicle.config`, :mod:`~sitl.vehicle.context`,
  :mod:`~sitl.vehicle.link`, :mod:`~sitl.vehicle.records`.
"""

from sitl.vehicle.config import AUTOPILOT_COMPID as AUTOPILOT_COMPID
from sitl.vehicle.config import CAMERA_COMPID as CAMERA_COMPID
from sitl.vehicle.config import COMPONENTS as COMPONENTS
from sitl.vehicle.config import EARTH_RADIUS_M as EARTH_RADIUS_M
from sitl.vehicle.config import FORCE_ARM_MAGIC as FORCE_ARM_MAGIC
from sitl.vehicle.config import GIMBAL_COMPID as GIMBAL_COMPID
from sitl.vehicle.config import INSTANT_READINESS as INSTANT_READINESS
from sitl.vehicle.config import LOOPBACK as LOOPBACK
from sitl.vehicle.config import ORIGIN_ALT_M as ORIGIN_ALT_M
from sitl.vehicle.config import ORIGIN_LAT_DEG as ORIGIN_LAT_DEG
from sitl.vehicle.config import ORIGIN_LON_DEG as ORIGIN_LON_DEG
from sitl.vehicle.config import SYSTEM_ID as SYSTEM_ID
from sitl.vehicle.config import Clock as Clock
from sitl.vehicle.config import Flavour as Flavour
from sitl.vehicle.config import MonotonicClock as MonotonicClock
from sitl.vehicle.config import SitlError as SitlError
from sitl.vehicle.config import UnknownModeError as UnknownModeError
from sitl.vehicle.config import VehicleConfig as VehicleConfig
from sitl.vehicle.mock import MockVehicle as MockVehicle
from sitl.vehicle.position import target_from_setpoint as target_from_setpoint
from sitl.vehicle.profiles import ARDUPILOT_MODES as ARDUPILOT_MODES
from sitl.vehicle.profiles import PX4_MODES as PX4_MODES
from sitl.vehicle.profiles import FirmwareProfile as FirmwareProfile
from sitl.vehicle.profiles import ModeKind as ModeKind
from sitl.vehicle.profiles import copter_limits_for as copter_limits_for
from sitl.vehicle.profiles import profile_for as profile_for
from sitl.vehicle.profiles import px4_custom_mode as px4_custom_mode
from sitl.vehicle.records import Counters as Counters
from sitl.vehicle.records import ReceivedCommand as ReceivedCommand
from sitl.vehicle.records import VehicleState as VehicleState
