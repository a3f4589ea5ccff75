"""A short seeded chaos run: random faults, invariants checked on what reached the vehicle."""

from __future__ import annotations

import asyncio

import pytest

from cinepilot.tools.chaos import FAULTS, chaos

pytestmark = pytest.mark.timeout(240)


def test_short_chaos_run_violates_nothing(tmp_path):
    result = asyncio.run(chaos(25.0, seed=7, out=tmp_path))
    assert result["faults_injected"] >= 4
    assert set(result["by_kind"]) <= set(FAULTS)
    assert result["commands_checked"] > 200
    assert result["invariant_violations"] == 0, result["violations"]
    assert result["max_recovery_s"] < 15.0
    assert result["max_heartbeat_passive_s"] <= 1.8
