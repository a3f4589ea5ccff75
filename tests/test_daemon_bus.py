"""The daemon's Zenoh outputs and its run-time shot input, over the real bus."""

from __future__ import annotations

import asyncio
import json
import sys

import pytest

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover - Python 3.10
    import tomli as tomllib


from cinepilot.config.shipped import shipped_config_path
from cinepilot.messages.plan import PLAN_SCHEMA, parse_plan
from cinepilot.messages.shots import SHOT_SCHEMA
from cinepilot.messages.status import STATUS_SCHEMA, parse_status
from sitl.system import flying_system

pytestmark = pytest.mark.timeout(120)


def test_status_and_plan_are_published_and_a_new_shot_is_taken(tmp_path):
    async def body() -> None:
        async with flying_system(tmp_path) as s:
            loop = asyncio.get_running_loop()
            got: dict[str, asyncio.Future[bytes]] = {
                "status": loop.create_future(), "plan": loop.create_future()
            }  # fmt: skip
            prefix = s.daemon.config.key_prefix()

            def catch(name: str):  # type: ignore[no-untyped-def]
                def cb(sample) -> None:  # type: ignore[no-untyped-def]
                    data = sample.payload.to_bytes()
                    loop.call_soon_threadsafe(
                        lambda: got[name].done() or got[name].set_result(data)
                    )

                return cb

            subs = [s.session.declare_subscriber(f"{prefix}/{n}", catch(n)) for n in got]  # type: ignore[attr-defined]
            status_raw = json.loads(await asyncio.wait_for(got["status"], 5.0))
            plan_raw = json.loads(await asyncio.wait_for(got["plan"], 5.0))
            for sub in subs:
                sub.undeclare()
            # The field names the console and `cinepilot status` read.
            assert status_raw["schema"] == STATUS_SCHEMA
            assert status_raw["inputs"]["targets"] and status_raw["link"]["alive"] is True
            assert plan_raw["schema"] == PLAN_SCHEMA and plan_raw["position_ned_m"]
            status, plan = parse_status(status_raw), parse_plan(plan_raw)
            assert status.state == "engaged" and status.engaged is True
            assert status.link.alive is True
            assert set(status.inputs.targets) == {"man", "woman"}
            assert status.solve.last_ms is not None and status.solve.failures == 0
            assert plan.steps == s.daemon.settings.horizon + 1 and plan.success

            # A new shot script at run time: the paper's seq. 3 alone, renamed.
            shots = tomllib.loads(shipped_config_path("paper").read_text())["shots"]
            shots["name"] = "director's cut"
            shots["sequences"] = [q for q in shots["sequences"] if q["name"].startswith("seq3")]
            shots["sequences"][0]["start_s"] = 0.0
            msg = json.dumps({"schema": SHOT_SCHEMA, "shots": shots}).encode()
            s.session.put(f"{prefix}/shot", msg)  # type: ignore[attr-defined]
            await s.wait(lambda: s.daemon.script.name == "director's cut", 5.0, "new shot")
            # A broken one is refused and counted; the running script stays.
            s.session.put(f"{prefix}/shot", b'{"schema": "cinepilot/shot/1", "shots": {"x": 1}}')  # type: ignore[attr-defined]
            await s.wait(lambda: s.daemon.rejects.get("shot:invalid", 0) >= 1, 5.0, "reject")
            assert s.daemon.script.name == "director's cut"

    asyncio.run(body())
