"""The offline closed loop on the paper's Fig. 6 schedule."""
import numpy as np
import pytest

from walker_dp_controller.closed_loop import FIG6_SCHEDULE, run_schedule, settle_table
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary


@pytest.fixture(scope="module")
def fig6():
    lib = PolicyLibrary.load(default_policy_dir("planar"))
    run = run_schedule(lib)
    return lib, run, settle_table(run)


def test_fig6_schedule_walks_from_standing_without_falling(fig6):
    _lib, run, _rows = fig6
    assert not run.fell
    assert run.top_pitch_rate[0] == 0.0
    assert run.top_time[-1] > 29.0


def test_every_switch_settles_within_a_few_steps(fig6):
    _lib, _run, rows = fig6
    assert [r["v"] for r in rows] == list(FIG6_SCHEDULE)
    for r in rows:
        assert r["steps_to_settle"] is not None and r["steps_to_settle"] <= 15, r
        assert abs(r["final_top_pitch_rate"] - r["desired_top_pitch_rate"]) <= 0.03


def test_settled_speed_matches_the_policy_equilibrium(fig6):
    lib, _run, rows = fig6
    for r in rows:
        eq = lib.by_v(r["v"]).equilibrium["forward_speed"]
        assert r["mean_forward_speed"] == pytest.approx(eq, rel=0.03)


def test_settle_table_detects_a_segment_that_never_settles(fig6):
    _lib, run, _rows = fig6
    bad = run.__class__(**{**run.__dict__})
    bad.desired_pitch_rate = run.desired_pitch_rate + 0.5  # impossible targets
    assert all(r["steps_to_settle"] is None for r in settle_table(bad))
