"""The wire: every message that crosses a process boundary, one versioned schema a module.

- :mod:`~cinepilot.messages.targets`: ``targets/<id>``, ``cinepilot/target/1`` (in);
- :mod:`~cinepilot.messages.lens`: ``lens/state`` (in) and ``lens/command`` (out);
- :mod:`~cinepilot.messages.shots`: ``shot`` (in) and ``shot/verdict`` (out);
- :mod:`~cinepilot.messages.status`: ``status``, ``cinepilot/status/1`` (out);
- :mod:`~cinepilot.messages.plan`: ``plan``, ``cinepilot/plan/1`` (out);
- :mod:`~cinepilot.messages.errors`: the one :class:`MessageError` and its :class:`Reason`,
  the counter keys of every reject;
- :mod:`~cinepilot.messages.strict_json`: the strict decoder and envelope check all share.

Pure: parsing and encoding only; no I/O, no clock, no logging. What a message means to a
receiver (is it too old, is the lens within its range) is the receiver's check.
"""
