"""The torso and roll walkers on seeded rough ground across processes: walker_sim and walker_dp_controller.

Separate processes over DDS, lockstep, watched from a probe node in this process
(ROS_DOMAIN_IDs 92 and 93 belong to this file).  Each walker walks from standing on
``terrain_amplitude:=0.03`` (each step's foothold 0 to 30 mm above or below the last, seed 7) at v = 5
without a fall, and the TOP pitch rates the probe sees are, bit for bit, those of the same closed
loop run here on the 1 ms simulator with the same seeded terrain (lockstep and seeded: the terrain the
sim node walks is ``Terrain.random(0.03, 7)``).
"""
from __future__ import annotations

import json

import numpy as np
import pytest
from std_msgs.msg import String

from ros_procs import Proc, exe, joint, ros_env
from test_ros_nodes import Walker, controller_proc, ros, sim_proc  # noqa: F401
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_sim import perturbations as pert
from walker_sim.ros_common import qos_profile
from walker_sim.simulator import simulator_for

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = [pytest.mark.xdist_group("ros"), pytest.mark.slow]

AMPLITUDE, SEED, SPEED, TOPS = 0.03, 7, 5.0, 20


def offline_rates(model: str, policy, n_tops: int) -> list:
    """TOP pitch rates of the closed loop on the 1 ms simulator from standing on the seeded terrain."""
    sim = simulator_for(model, terrain=pert.Terrain.random(AMPLITUDE, SEED))
    rates = [sim.omega]
    while len(rates) < n_tops:
        extra = (sim.psi,) if model == "torso" else sim.last_top_roll
        acts = policy.lookup(np.array([sim.last_top_rate, *extra]))
        sim.set_action(float(acts["step_angle"]), float(acts["ankle_torque"]),
                       float(acts["torso_target" if model == "torso" else "step_roll"]))
        ev = sim.run_to_top(10.0)
        assert ev is not None and ev.kind == "top", (model, len(rates), sim.fall_reason)
        rates.append(ev.pitch_rate)
    return rates


@pytest.mark.parametrize("model, domain", [("torso", 92), ("roll", 93)])
def test_walks_seeded_terrain_without_a_fall_across_processes(ros, tmp_path, model, domain):
    policy = PolicyLibrary.load(default_policy_dir(model)).by_v(SPEED)
    env, probe = ros(domain)
    w = Walker(probe)
    config = probe.collect(String, "perturbations", qos_profile("perturbations"))
    with sim_proc(env, tmp_path, f"model:={model}", "real_time_factor:=0.0", "lockstep_max_factor:=5.0",
                  "command_timeout:=10.0", f"seed:={SEED}", f"terrain_amplitude:={AMPLITUDE}") as sim:
        probe.wait_for(lambda: w.tops, 30, "TOP 0", [sim])
        with controller_proc(env, tmp_path, f"model:={model}", "wait_for_subscribers:=1",
                             f"initial_speed:={policy.equilibrium['forward_speed']!r}") as ctl:
            procs = [sim, ctl]
            probe.wait_for(lambda: len(w.tops) >= TOPS, 120, f"{TOPS} TOPs on terrain", procs)
            probe.wait_for(lambda: config, 10, "the perturbations config", procs)
            st = w.last_status()
            assert st["fallen"] == "false" and st["commands_rejected"] == "0", st
            assert sim.stop() == 0 and ctl.stop() == 0
    announced = json.loads(config[0].data)
    assert announced["kind"] == "config"
    assert announced["terrain"] == pert.Terrain.random(AMPLITUDE, SEED).to_dict()
    got = w.rates()[:TOPS]
    assert [int(joint(t, "step_index")) for t in w.tops[:TOPS]] == list(range(TOPS))
    assert got == offline_rates(model, policy, TOPS)
    # the ground is rough: the TOP rate keeps moving instead of settling on the flat-ground cycle
    tail = np.array(got[10:])
    target = policy.equilibrium["top_pitch_rate"]
    assert np.max(np.abs(tail - target)) > 0.005 and np.all(np.abs(tail - target) < 0.5)


def test_a_walker_without_terrain_refuses_it(tmp_path):
    """terrain_amplitude with model:=leg_mass (its swinging legs' guard is flat ground): no start, and why."""
    with Proc([exe("walker_sim"), "--ros-args", "-p", "model:=leg_mass", "-p", "terrain_amplitude:=0.01"],
              ros_env(92, tmp_path), tmp_path / "leg_mass.log") as sim:
        assert sim.wait_exit(30) == 2
    out = sim.output()
    assert "cannot start" in out and "not available for the leg_mass model" in out and "flat ground" in out
