"""A console server and its ground link, running for one test scenario."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from cinepilot.adapters.zenoh_session import free_tcp_port
from cinepilot.config.model import CinepilotConfig
from cinepilot.console.link import GroundLink
from cinepilot.console.server import ConsoleServer


@asynccontextmanager
async def serving_console(
    config: CinepilotConfig, port: int | None = None
) -> AsyncIterator[tuple[ConsoleServer, GroundLink]]:
    """Start the link, then the page on 127.0.0.1 (``port``, default a free one); close
    both, server first, however the scenario ends once both are up."""
    link = GroundLink(config)
    server = ConsoleServer(config, link, "127.0.0.1", port if port is not None else free_tcp_port())
    await link.start()
    await server.start()
    try:
        yield server, link
    finally:
        await server.close()
        await link.close()
