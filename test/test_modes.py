"""The controller's walk / stop / stand mode machine without ROS."""
import math

from walker_dp_controller.modes import STANDING, STOPPING, WALK, ModeMachine, SpeedDecision


def test_zero_speed_stops_at_the_next_top_then_stands_until_a_speed():
    m = ModeMachine(can_stand=True)
    assert m.on_top(False) == "policy" and not m.wants_stopping_step
    assert m.on_speed(0.0) == SpeedDecision(stop=True) and m.mode == STOPPING
    assert m.on_speed(0.0) == SpeedDecision()            # already stopping: nothing new
    assert m.wants_stopping_step
    assert m.on_top(False) == "slowest" and m.mode == STOPPING   # no step reaches the basin yet
    assert m.on_top(True) == "stand" and m.mode == STANDING
    assert m.on_speed(0.0) == SpeedDecision()            # standing stays standing
    assert m.on_speed(float("nan")) == SpeedDecision(switch=True) and m.mode == STANDING
    assert m.on_speed(1.0) == SpeedDecision(start=True, switch=True) and m.mode == WALK
    assert m.on_speed(1.5) == SpeedDecision(switch=True)


def test_stop_before_it_took_the_step_walks_on():
    m = ModeMachine(can_stand=True)
    m.on_speed(0.0)
    assert m.on_speed(1.0) == SpeedDecision(switch=True) and m.mode == WALK
    assert m.on_top(True) == "policy"


def test_a_walker_that_cannot_stand_takes_zero_as_the_slowest_speed():
    m = ModeMachine(can_stand=False)
    assert m.on_speed(0.0) == SpeedDecision(switch=True, cannot_stand=True) and m.mode == WALK
    assert m.on_top(True) == "policy"
    assert not m.on_speed(math.inf).start
