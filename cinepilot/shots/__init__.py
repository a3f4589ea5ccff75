"""Shot scripts: the director's timeline, canonical shot presets and the MPC references.

- :mod:`cinepilot.shots.script`: sequences, objectives, the timeline and its blends;
- :mod:`cinepilot.shots.presets`: canonical shots (close-up, cowboy, high-angle, ...);
- :mod:`cinepilot.shots.references`: (script, time, predicted targets) -> references;
- :mod:`cinepilot.shots.targets`: body points of the targets.

Pure: no I/O, no clock. The config loader (:mod:`cinepilot.config`) builds scripts from
TOML; nothing here knows about files.
"""
