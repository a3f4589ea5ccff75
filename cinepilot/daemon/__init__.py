"""The asyncio service: engagement state machine, MPC tick, streamers, health."""
