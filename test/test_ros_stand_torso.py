"""The walker with a torso stops, stands and walks again on the real nodes (ROS_DOMAIN_ID 95).

walker_sim and walker_dp_controller with model:=torso as separate processes,
watched from a probe node: cmd_vel 0 -> the stopping step at the next TOP
(with its torso target, from the stopping table) -> the 4-D 1 ms standing law
that the controller hands over on stand_law -> at rest within 5 s of sim time
-> a new speed walks again.  Once in lockstep (and settling on the new
policy), once paced at real_time_factor 1.
"""
from __future__ import annotations

import re

import pytest

from ros_procs import joint, stamp_ns, status_values
from test_ros_nodes import Walker, controller_proc, ros, settled_within, sim_proc  # noqa: F401
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = [pytest.mark.xdist_group("ros"), pytest.mark.slow]

TORSO = PolicyLibrary.load(default_policy_dir("torso"))


def _at_rest(s):
    return (s.get("state") == "balancing" and abs(float(s["stance_pitch"])) < 0.02
            and abs(float(s["stance_pitch_rate"])) < 0.02 and abs(float(s["torso_pitch"])) < 0.02)


#: (sim parameters, TOPs walked before cmd_vel 0, s of standing checked, TOPs walking again, wait s)
PACING = {
    "lockstep": (("real_time_factor:=0.0", "lockstep_max_factor:=5.0", "command_timeout:=10.0"), 8, 2.0, 14, 30),
    "real time": (("real_time_factor:=1.0",), 6, 1.0, 6, 10),
}


@pytest.mark.parametrize("pacing", list(PACING))
def test_torso_walker_stops_rests_and_walks_again(ros, tmp_path, pacing):
    """Lockstep, and paced at real_time_factor 1 (the stopping step answers its TOP like any command,
    from the stopping table): cmd_vel 0 stops the walker at the next TOP, it rests within 5 s of sim
    time with no TOPs, and a new speed walks again (in lockstep: settled on the new policy)."""
    sim_params, walk, stand_s, again, wait = PACING[pacing]
    env, probe = ros(95)
    w = Walker(probe)
    first, target = TORSO.by_v(5.0), TORSO.by_v(1.0)
    with sim_proc(env, tmp_path, "model:=torso", "status_rate:=20.0", *sim_params) as sim:
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        with controller_proc(env, tmp_path, "model:=torso", "wait_for_subscribers:=1",
                             f"initial_speed:={first.equilibrium['forward_speed']!r}") as ctl:
            procs = [sim, ctl]
            probe.wait_for(lambda: w.cmd_vel.get_subscription_count() > 0, 30, "controller", procs)
            probe.wait_for(lambda: len(w.tops) >= walk, 60, f"{walk} TOPs at v = 5", procs)
            w.send_speed(0.0)
            w.wait_status(lambda s: s.get("state") == "balancing", "the standing law", procs, wait)
            stop_top = w.tops[-1]                     # the TOP that got the stopping step
            n_tops = len(w.tops)
            stop_cmd = next(c for c in reversed(w.cmds) if stamp_ns(c) == stamp_ns(stop_top))
            assert "stand" in stop_cmd.name and joint(stop_cmd, "stand") == 1.0
            st = w.wait_status(_at_rest, "at rest", procs, wait)
            rest_t = float(st["sim_time"])
            assert rest_t - stamp_ns(stop_top) * 1e-9 <= 5.0      # rests within 5 s of sim time
            w.wait_status(lambda s: float(s["sim_time"]) >= rest_t + stand_s, f"{stand_s} s standing", procs, wait)
            standing = [status_values(m) for m in w.status]
            standing = [s for s in standing if rest_t <= float(s["sim_time"]) <= rest_t + stand_s]
            assert len(standing) >= 15 * stand_s and all(_at_rest(s) for s in standing)
            assert len(w.tops) == n_tops                          # no TOPs while standing
            w.send_speed(target.equilibrium["forward_speed"])
            probe.wait_for(lambda: len(w.tops) >= n_tops + again, 60, f"{again} TOPs walking again", procs)
            st = w.last_status()
            assert st["fallen"] == "false" and st["state"] == "walking"
            if pacing == "lockstep":
                assert settled_within(w.rates(), n_tops, target.equilibrium["top_pitch_rate"])
            else:
                assert float(st["top_pitch_rate"]) > 0.2          # walking, not creeping
            assert sim.stop() == 0 and ctl.stop() == 0
    assert "standing law received: 41 x 41 x 11 x 9 table of 2 actions" in sim.output()
    out = ctl.output()
    assert "stopping steps from a table of 121 x 8 x 5 TOP states" in out
    assert re.search(r"stopping step at TOP \d+ .*chosen in [0-9.]+ ms", out)
