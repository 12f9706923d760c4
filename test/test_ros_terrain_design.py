"""The terrain-aware policies against the flat-ground ones on the same seeded rough ground, over the real nodes.

Separate processes over DDS (ROS_DOMAIN_ID 96 belongs to this file), lockstep, watched from a probe
node in this process.  For each seed the two sets walk side by side in their own namespaces: a
walker_sim with ``terrain_amplitude:=A`` and that seed, and a walker_dp_controller with the set's
``policy_dir`` and the same commanded speed (the flat set's v = 1.5 equilibrium speed, 0.855 m/s).
A = 28 mm is 1.18 x the flat set's terrain limit at that speed (23.7 mm over seeds 0-9 in
docs/robustness.md): the terrain-aware set walks at least as many steps before a fall as the flat set
on every seed, and more in total (seeds 0 and 1: 92 and 18 steps against 100 and 100, the same numbers
as the 1 ms closed loop offline; docs/terrain_design.md has seeds 0-9).
"""
from __future__ import annotations

import pytest

from test_ros_nodes import Walker, controller_proc, ros, sim_proc  # noqa: F401
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary

# starts ROS processes: one test at a time, on one pytest-xdist worker (see the Makefile's test target)
pytestmark = [pytest.mark.xdist_group("ros"), pytest.mark.slow]

DOMAIN = 96
AMPLITUDE, SEEDS, STEPS = 0.028, (0, 1), 100
FLAT = default_policy_dir("planar")
TERRAIN = FLAT.parent / "planar_terrain"
SPEED = PolicyLibrary.load(FLAT).by_v(1.5).equilibrium["forward_speed"]


def steps_before_a_fall(w: Walker) -> int:
    """TOPs after TOP 0 that the walker reached (STEPS when it did not fall)."""
    return min(len(w.tops) - 1, STEPS)


def test_terrain_design_walks_further_on_the_same_seeded_ground(ros, tmp_path):
    env, probe = ros(DOMAIN)
    walked = {"flat": [], "terrain": []}
    for seed in SEEDS:
        sets = {"flat": FLAT, "terrain": TERRAIN}
        ws = {k: Walker(probe, ns=f"/s{seed}_{k}") for k in sets}
        for k in sets:
            (tmp_path / f"{k}{seed}").mkdir()
        sims = {k: sim_proc(env, tmp_path / f"{k}{seed}", "real_time_factor:=0.0", "lockstep_max_factor:=0.0",
                            "command_timeout:=10.0", f"seed:={seed}", f"terrain_amplitude:={AMPLITUDE}",
                            ns=ws[k].ns) for k in sets}
        with sims["flat"] as sim_f, sims["terrain"] as sim_t:
            probe.wait_for(lambda: all(w.tops for w in ws.values()), 30, "TOP 0 of both sims", [sim_f, sim_t])
            ctls = {k: controller_proc(env, tmp_path / f"{k}{seed}", f"policy_dir:={sets[k]}",
                                       f"initial_speed:={SPEED!r}", "wait_for_subscribers:=1", ns=ws[k].ns)
                    for k in sets}
            with ctls["flat"] as ctl_f, ctls["terrain"] as ctl_t:
                procs = [sim_f, sim_t, ctl_f, ctl_t]

                def done(w):
                    return len(w.tops) > STEPS or w.last_status().get("fallen") == "true"
                probe.wait_for(lambda: all(done(w) for w in ws.values()), 60,
                               f"{STEPS} steps or a fall on seed {seed}", procs)
                for k, w in ws.items():
                    assert w.last_status()["commands_rejected"] == "0", (k, w.last_status())
                    walked[k].append(steps_before_a_fall(w))
                assert ctl_f.stop() == 0 and ctl_t.stop() == 0
            assert sim_f.stop() == 0 and sim_t.stop() == 0
    print("steps before a fall", walked)
    assert all(t >= f for f, t in zip(walked["flat"], walked["terrain"])), walked
    assert sum(walked["terrain"]) > sum(walked["flat"]), walked
    assert min(walked["flat"]) < STEPS          # the ground is rough enough to trip the flat set
