"""``make demo`` keeps working: the tray scenario over DDS, recorded (shortened here)."""

from __future__ import annotations

import pytest
from wip_msgs_py.bag import BagReader, read_info
from wip_sim_bridge.experiments import demo


@pytest.mark.dds
def test_demo_runs_the_stack_and_records(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(demo, "DEMO_DIR", tmp_path / "demo")
    assert demo.main(["--duration", "0.3"]) == 0
    bag = tmp_path / "demo" / "bag"
    stamps: dict[str, set[int]] = {"/joint_states": set(), "/wbc/effort_command": set()}
    for m, msg in BagReader(bag).decoded(list(stamps)):
        stamps[m.topic].add(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec)
    # 0.3 s at the 10 ms control period: states 0 .. 0.30 s, every one answered by the wbc (the
    # t = 0 state may be sent more than once while the sim waits for the first command)
    expected = {k * 10_000_000 for k in range(31)}
    assert stamps["/joint_states"] == stamps["/wbc/effort_command"] == expected
    counts = {t.name: t.message_count for t in read_info(bag).topics}
    assert counts["/wip/balance_command"] == 4 and counts["/wip/plan"] == 1
    out = capsys.readouterr().out
    assert "falls                       0" in out and "result: ok" in out
