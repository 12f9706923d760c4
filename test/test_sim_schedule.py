"""The simulator node's schedule without ROS: pacing, TOP answers, the start gate, status, markers."""
import pytest

from walker_sim.ros_msgs import StepCommand
from walker_sim.sim_schedule import (LEVEL, MARKERS, MESSAGE, STALE, Pacer, StartGate, TopAnswers,
                                     markers_for, status_message)

MS = 1_000_000


def test_pacer_spaces_boundaries_by_the_factor_and_reanchors_far_behind():
    p = Pacer()
    assert p.deadline(5_000 * MS, 0, 1.0) == (5_000 * MS, 0)          # anchored at the first ask
    assert p.deadline(5_000 * MS, 10 * MS, 1.0) == (5_010 * MS, 0)
    assert p.deadline(5_000 * MS, 10 * MS, 2.0) == (5_005 * MS, 0)    # 2x real time: half the wall
    # 50 ms behind: still on the schedule (due in the past)
    assert p.deadline(5_060 * MS, 10 * MS, 1.0) == (5_010 * MS, 0)
    # more than 100 ms behind: restart from now, and say by how much
    due, behind = p.deadline(5_200 * MS, 20 * MS, 1.0)
    assert due == 5_200 * MS and behind == 180 * MS and p.anchor == (5_200 * MS, 20 * MS)
    p.restart()
    assert p.deadline(9_000 * MS, 30 * MS, 1.0) == (9_000 * MS, 0)


def _cmd(stamp, step=None, stand=False):
    return StepCommand(stamp, 0.5, 0.1, step, stand=stand)


def test_top_answers_apply_one_command_per_top():
    a = TopAnswers()
    a.new_top(100 * MS, 7_000 * MS)
    kw = dict(base_ns=0, fallen=False, can_stand=True, have_law=True)
    assert a.vet(_cmd(100 * MS, 3), 3, **kw) is None
    a.accept((0.5, 0.1), 7_000 * MS + 1_500_000, late=False)
    assert a.answered and a.last_good == (0.5, 0.1) and a.latency_us == 1500
    assert "already answered" in a.vet(_cmd(100 * MS), 3, **kw)
    assert a.vet(_cmd(50 * MS), 3, **kw) == STALE and a.stale == 1
    assert "answers no TOP" in a.vet(_cmd(200 * MS), 3, **kw)
    a.new_top(300 * MS, 8_000 * MS)
    assert not a.answered
    assert "step_index 2 does not match" in a.vet(_cmd(300 * MS, 2), 3, **kw)
    assert "fallen" in a.vet(_cmd(300 * MS), 3, **{**kw, "fallen": True})
    assert "only available for the planar" in a.vet(_cmd(300 * MS, stand=True), 3,
                                                     **{**kw, "can_stand": False})
    assert "no stand_law" in a.vet(_cmd(300 * MS, stand=True), 3, **{**kw, "have_law": False})
    a.reject("why")
    a.accept((0.4, 0.0), 8_000 * MS, late=True)
    assert a.counters() == {"commands_applied": 2, "commands_late": 1, "commands_stale": 1,
                            "commands_rejected": 1, "command_timeouts": 0,
                            "command_latency_us": 0, "last_rejection": "why"}


def test_a_timeout_falls_back_on_the_last_good_command():
    a = TopAnswers()
    a.new_top(MS, 0)
    assert a.time_out() is None and not a.answered and a.timeouts == 1
    a.accept((0.5, 0.1), 0, late=False)
    a.new_top(2 * MS, 0)
    assert a.time_out() == (0.5, 0.1) and a.answered and a.timeouts == 2


def test_start_gate_starts_with_enough_subscribers_and_logs_every_period():
    g = StartGate(2, log_period_s=5.0)
    assert g.poll([], 0.0) == "log"
    assert g.poll(["/rec"], 1.0) is None
    assert g.poll(["/rec"], 5.0) == "log"
    assert g.poll(["/rec", "/demo"], 6.0) == "start"
    assert StartGate(0).poll([], 0.0) == "start"


def test_status_levels_and_messages_cover_every_state():
    assert set(LEVEL) == set(MESSAGE) and set(LEVEL.values()) == {"ok", "warn", "error"}
    assert status_message("walking", "", 4) == "walking"
    assert status_message("fallen", "fell_back", 4) == "fallen (fell_back) at step 4; call ~/reset"


@pytest.mark.parametrize("torso", [False, True])
def test_markers_name_stick_figure_parts(torso):
    specs = markers_for(torso)
    assert [m[0] for m in specs] == list(range(6 if torso else 5))
    assert ("torso" in [m[5] for m in specs]) == torso and specs == MARKERS[:len(specs)]
