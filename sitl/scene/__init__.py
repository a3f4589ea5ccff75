"""The simulated scene: people walking on scripted paths, their noisy tracks, the scenery.

:class:`Scene` (:mod:`~sitl.scene.world`) is what the SITL and the evaluation use; it is
built from :mod:`~sitl.scene.paths` (how a person walks a script),
:mod:`~sitl.scene.scripts` (who walks what in each scenario, the park's timeline) and
:mod:`~sitl.scene.scenery` (the park's static objects).
"""

from sitl.scene.paths import PATH_STEP_S as PATH_STEP_S
from sitl.scene.paths import CircleLeg as CircleLeg
from sitl.scene.paths import Leg as Leg
from sitl.scene.paths import PersonPath as PersonPath
from sitl.scene.paths import PersonScript as PersonScript
from sitl.scene.paths import SceneError as SceneError
from sitl.scene.paths import Vec3 as Vec3
from sitl.scene.scenery import PATH_CLEARANCE_M as PATH_CLEARANCE_M
from sitl.scene.scenery import Rgb as Rgb
from sitl.scene.scenery import SceneObject as SceneObject
from sitl.scene.scenery import park_objects as park_objects
from sitl.scene.scripts import PAIR_HALF_SPACING_M as PAIR_HALF_SPACING_M
from sitl.scene.scripts import SCENARIOS as SCENARIOS
from sitl.scene.scripts import park_scripts as park_scripts
from sitl.scene.scripts import scenario_scripts as scenario_scripts
from sitl.scene.world import ObservationNoise as ObservationNoise
from sitl.scene.world import PersonTruth as PersonTruth
from sitl.scene.world import Scene as Scene
from sitl.scene.world import default_body_points_frd_m as default_body_points_frd_m
