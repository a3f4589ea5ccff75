"""The backends' shared base: which HEARTBEAT is the autopilot's, and whose rules apply.

Raw HEARTBEATs are sent over loopback to a real pymavlink link, so what is checked is what
the link makes of them: a GCS or another vehicle is heard but is not the autopilot, and the
autopilot heard decides ``link.profile`` over the configured one.
"""

from __future__ import annotations

import asyncio
import math
from typing import Any

from pymavlink import mavutil
from pymavlink.dialects.v20 import ardupilotmega as mav

from cinepilot.adapters.autopilot import ARDUPILOT, PX4
from cinepilot.adapters.autopilot.px4 import px4_custom_mode
from cinepilot.adapters.vehicle import FlightMode, LinkSettings, open_vehicle_link
from tests.test_vehicle_link import free_port, run


def sender(port: int, system: int) -> Any:
    """A MAVLink 2 sender to the link on ``port``, as component 1 of ``system``."""
    conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=system)
    conn.mav = mav.MAVLink(conn, srcSystem=system, srcComponent=1)
    return conn


def test_the_heard_autopilot_decides_the_profile() -> None:
    async def body() -> None:
        port = free_port()
        settings = LinkSettings(connection=f"udpin:127.0.0.1:{port}", flavour="ardupilot")
        link = open_vehicle_link("pymavlink", settings)
        await link.start()
        # Two senders on system 1 component 1 (the configured autopilot's ids) and one
        # other vehicle, system 7.
        own, other = sender(port, 1), sender(port, 7)
        try:
            assert link.profile is ARDUPILOT  # nothing heard yet: the configured one
            offboard = px4_custom_mode(6)
            own.mav.heartbeat_send(mav.MAV_TYPE_GCS, mav.MAV_AUTOPILOT_PX4, 0, offboard, 0)
            other.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, 0, 0, 0)
            # Loopback keeps the order: once system 7 is heard, so was the GCS before it.
            t = await link.wait_for(lambda t: any(h.system_id == 7 for h in t.heard), 5.0)
            assert {(h.system_id, h.mav_type) for h in t.heard} == {(1, 6), (7, 2)}
            assert t.heartbeat_s is None and not link.link_alive
            assert link.profile is ARDUPILOT
            armed = mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
            own.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_PX4, armed,
                                   offboard, mav.MAV_STATE_ACTIVE)  # fmt: skip
            t = await link.wait_for(lambda t: t.heartbeat_s is not None, 5.0)
            assert link.link_alive and t.armed
            assert link.profile is PX4 and settings.profile is ARDUPILOT
            assert t.flight_mode is FlightMode.GUIDED  # decoded by PX4's rules
            assert math.isfinite(t.heartbeat_age_s)
        finally:
            own.close()
            other.close()
            await link.close()

    run(body)


def test_a_lost_heartbeat_is_a_link_loss() -> None:
    async def body() -> None:
        port = free_port()
        settings = LinkSettings(connection=f"udpin:127.0.0.1:{port}", heartbeat_timeout_s=0.3)
        link = open_vehicle_link("pymavlink", settings)
        await link.start()
        own = sender(port, 1)
        try:
            own.mav.heartbeat_send(mav.MAV_TYPE_QUADROTOR, mav.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 4, 0)
            await link.wait_for(lambda t: t.heartbeat_s is not None, 5.0)
            assert link.telemetry.flight_mode is FlightMode.GUIDED  # ArduCopter mode 4
            # The watchdog notifies the waiters itself: nothing else arrives.
            await asyncio.wait_for(_until_lost(link), 5.0)
            assert link.counters.link_losses == 1
        finally:
            own.close()
            await link.close()

    run(body)


async def _until_lost(link: object) -> None:
    from cinepilot.adapters.vehicle import VehicleLink

    assert isinstance(link, VehicleLink)
    updates = link.telemetry_updates()
    try:
        async for _t in updates:
            if link.counters.link_losses:
                return
    finally:
        await updates.aclose()
