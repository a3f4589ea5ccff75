"""The director's side, on the ground computer: a Zenoh client of the drone's network.

- :mod:`cinepilot.console.link`: the session (status, plan, tracks and shot verdicts in;
  shot scripts out, never anything that commands the vehicle);
- :mod:`cinepilot.console.view`: what the page draws, from the tracks and the plan (the
  predicted camera frame, the top-down map, the timeline), as plain numbers;
- :mod:`cinepilot.console.server`: the web page and its API (aiohttp), ``cinepilot
  console``.
"""
