"""The engagement state machine (SPEC section 3 "Engagement" and section 4). Pure.

cinepilot flies the vehicle only while it is armed, airborne and in the guided mode of
its autopilot, with a live link and fresh state. Each evaluation returns the state and
the reason, which the status carries.

- PASSIVE: nothing is commanded (no link, disarmed, on the ground, no state yet).
- READY: armed and airborne, link and state fine, but not in the guided mode. On PX4 the
  hold setpoint is streamed, because OFFBOARD can only be entered on a live stream, except
  for a lockout after the pilot has left OFFBOARD (they took over: stop within a cycle).
- ENGAGED: guided and a fresh plan towards fresh targets: plan, gimbal and lens follow.
- HOLDING: guided but the targets are stale beyond coasting, or the plan is a fallback
  that has run out: hold position, gimbal and lens.
- FAILSAFE: guided but the vehicle state is stale or not finite: nothing is commanded
  (the autopilot's own setpoint timeout takes over).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class Engagement(enum.Enum):
    PASSIVE = "passive"
    READY = "ready"
    ENGAGED = "engaged"
    HOLDING = "holding"
    FAILSAFE = "failsafe"


@dataclass(frozen=True)
class EngagementInputs:
    link_alive: bool
    guided: bool
    armed: bool
    airborne: bool
    state_fresh: bool
    targets_fresh: bool
    plan_fresh: bool
    plan_is_hold: bool


@dataclass(frozen=True)
class Decision:
    state: Engagement
    reason: str

    @property
    def commands_vehicle(self) -> bool:
        return self.state in (Engagement.ENGAGED, Engagement.HOLDING)


def decide(i: EngagementInputs) -> Decision:
    """The engagement state for these inputs, with the first reason that applies."""
    if not i.link_alive:
        return Decision(Engagement.PASSIVE, "autopilot heartbeat lost")
    if not i.armed:
        return Decision(Engagement.PASSIVE, "disarmed")
    if not i.airborne:
        return Decision(Engagement.PASSIVE, "on the ground")
    if not i.guided:
        if not i.state_fresh:
            return Decision(Engagement.PASSIVE, "vehicle state stale")
        return Decision(Engagement.READY, "waiting for the guided mode")
    if not i.state_fresh:
        return Decision(Engagement.FAILSAFE, "vehicle state stale in the guided mode")
    if not i.targets_fresh:
        return Decision(Engagement.HOLDING, "targets stale: holding")
    if not i.plan_fresh or i.plan_is_hold:
        return Decision(Engagement.HOLDING, "no fresh plan: holding")
    return Decision(Engagement.ENGAGED, "flying the shot")
