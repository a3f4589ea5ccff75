"""The people's scripts for each scenario.

The park (the paper's section V; seven sequences of 15 s, then 5 s to come to rest)
---------------------------------------------------------------------------------
The man walks on the woman's left, 1.8 m apart, unless they are apart (30-60 s).

====  ========  ===========================================================================
blk   time [s]  what happens (positions: the pair's centre, or the person, north/east [m])
====  ========  ===========================================================================
1     0-15      side by side, north at 1.2 m/s, from (-20, 0) to (-2, 0)
2     15-30     a 12 s right turn (radius ~9 m) to the east, then 3 s straight, to
                (6.7, 12.3): seq. 2, the high-angle shot of the man
3     30-45     both stop at (6.7, 14.1) (30-33); the man walks off east to (7.6, 19.5),
                makes a tight left U-turn (39-44) to (10.5, 19.5) and walks back west; the
                woman stands at (5.8, 14.1) and turns in place 45 deg left to watch him:
                seq. 3, only the man in focus, the woman at another depth
4     45-60     the man U-turns left again (50-55) to (7.6, 12.3), walks east and stops back
                at her side at 58; she turns back east; both stand still until 60
5     60-75     side by side again: off east at 1.0 m/s, a left turn to the north, to
                (15.6, 20.5): seq. 5, the cowboy shot of the woman with the man on the left
6     75-90     faster (1.4 m/s), a wide left turn to the west, to (26.8, 8.6)
7     90-105    slower (1.0 m/s), a left turn to the south, to (17.9, 0.2)
-     105-110   they slow down and stop, side by side, at (15.9, 0.2), facing south
====  ========  ===========================================================================

Everyone stays within 33 m of the origin.

Other scenarios: ``walk`` (the man alone, north at 1.2 m/s in a straight line),
``circle`` (the man alone on an 8 m circle round the origin at 1.2 m/s) and ``standing``
(both standing still, facing west, 1.8 m apart, 10 m north of the origin).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from sitl.scene.paths import CircleLeg, Leg, PersonScript, SceneError

SCENARIOS = ("park", "walk", "circle", "standing")
#: Half the distance between the man and the woman when they walk side by side [m].
PAIR_HALF_SPACING_M = 0.9


def _pair(legs: Sequence[Leg]) -> tuple[list[Leg], list[Leg]]:
    """The man's (left) and the woman's (right) legs for walking the same path together."""
    d = PAIR_HALF_SPACING_M
    return [replace(g, lateral_m=-d) for g in legs], [replace(g, lateral_m=d) for g in legs]


def park_scripts() -> tuple[PersonScript, PersonScript]:
    """The man and the woman of the paper's park scene (see the module docstring)."""
    half_pi = math.pi / 2.0
    man: list[Leg] = []
    woman: list[Leg] = []

    def together(*legs: Leg) -> None:
        m, w = _pair(legs)
        man.extend(m)
        woman.extend(w)

    together(Leg(15.0, 1.2))  # 1: north, side by side
    together(Leg(12.0, 1.2, half_pi), Leg(3.0, 1.2))  # 2: right turn to the east
    together(Leg(3.0, 0.0))  # 3: both stop
    # 3-4: the man's out-and-back loop closes on itself: out 1.8 + 3.6 m, back 7.2 m, in
    # 1.8 m; the two equal U-turns cancel sideways and along.
    man.extend(
        [
            Leg(3.0, 1.2),
            Leg(3.0, 1.2),
            Leg(5.0, 1.2, -math.pi),
            Leg(6.0, 1.2),
            Leg(5.0, 1.2, -math.pi),
            Leg(3.0, 0.0),
            Leg(2.0, 0.0),
        ]
    )
    woman.extend([Leg(3.0, 0.0, -math.pi / 4), Leg(19.0, 0.0), Leg(3.0, 0.0, math.pi / 4)])
    woman.append(Leg(2.0, 0.0))
    together(Leg(3.0, 1.0), Leg(8.0, 1.0, -half_pi), Leg(4.0, 1.0))  # 5: left, to the north
    together(Leg(3.0, 1.4), Leg(9.0, 1.4, -half_pi), Leg(3.0, 1.4))  # 6: left, to the west
    together(Leg(3.0, 1.0), Leg(8.0, 1.0, -half_pi), Leg(4.0, 1.0))  # 7: left, to the south
    together(Leg(4.0, 0.0), Leg(1.0, 0.0))  # come to rest
    d = PAIR_HALF_SPACING_M
    return (
        PersonScript("man", 1.80, (-20.0, -d), 0.0, 1.2, tuple(man)),
        PersonScript("woman", 1.65, (-20.0, d), 0.0, 1.2, tuple(woman)),
    )


def scenario_scripts(scenario: str) -> tuple[PersonScript, ...]:
    """The people of a named scenario (one of :data:`SCENARIOS`)."""
    if scenario == "park":
        return park_scripts()
    if scenario == "walk":
        return (PersonScript("man", 1.80, (-15.0, 3.0), 0.0, 1.2, (Leg(120.0, 1.2),)),)
    if scenario == "circle":
        radius_m, speed_m_s, duration_s = 8.0, 1.2, 600.0
        # Starting west of the origin heading north, a right turn circles the origin.
        turn = speed_m_s / radius_m * duration_s
        legs = (CircleLeg(duration_s, speed_m_s, turn),)
        return (PersonScript("man", 1.80, (0.0, -radius_m), 0.0, speed_m_s, legs),)
    if scenario == "standing":
        d = PAIR_HALF_SPACING_M
        west = -math.pi / 2.0
        return (
            PersonScript("man", 1.80, (10.0 - d, 0.0), west, 0.0, (Leg(1.0, 0.0),)),
            PersonScript("woman", 1.65, (10.0 + d, 0.0), west, 0.0, (Leg(1.0, 0.0),)),
        )
    raise SceneError(f"unknown scenario {scenario!r}; known: {', '.join(SCENARIOS)}")
