"""The asyncio service, as parts with one job each, wired by :mod:`.service`.

Pure, no I/O: :mod:`.engagement` (the state machine), :mod:`.controller` (the tick, plan
following and clamp, shared with the offline evaluation), :mod:`.history` (the camera's
recent past). Parts of the running daemon: :mod:`.inputs`, :mod:`.vehicle_state`,
:mod:`.planner`, :mod:`.commander`, :mod:`.autopilot`, :mod:`.status`, sharing
:mod:`.shared` and reaching the clock, log, link and bus through :mod:`.host`. Outputs
beside them: :mod:`.foxglove_live`, :mod:`.sdnotify`.
"""
