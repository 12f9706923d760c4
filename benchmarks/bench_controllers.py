"""Controller compute: per TOP event for each controller type, and per 1 ms tick while standing.

Times the work the controller node does for one TOP (the law lookup at the
TOP pitch rate) for dp, dp blended, gain_scheduled and lqr, the stopping
step chosen at a TOP (the search over every candidate step, and the stopping
table that replaces it, for the planar walker and the walker with a torso),
and the standing law plus one simulator tick in stand mode. Medians over many
calls, in microseconds.
"""
from __future__ import annotations

import platform
import time

import numpy as np

from walker_dp_controller.control_laws import LawFactory
from walker_dp_controller.paths import default_policy_dir
from walker_dp_controller.policy import PolicyLibrary
from walker_dp_controller.standing import load_standing_law, stopping_search, stopping_step
from walker_sim.simulator import Simulator


def per_call_us(fn, args_list, repeat=3):
    best = []
    for _ in range(repeat):
        t = time.perf_counter()
        for a in args_list:
            fn(*a)
        best.append((time.perf_counter() - t) / len(args_list) * 1e6)
    return float(np.median(best))


def main():
    lib = PolicyLibrary.load(default_policy_dir("planar"))
    xs = [(float(x),) for x in np.random.default_rng(0).uniform(0, 2, 2000)]
    speed = 0.5 * (lib.speeds[5] + lib.speeds[6])
    print(f"# controller compute  ({platform.machine()}, {time.strftime('%Y-%m-%d')})")
    print(f"{'what':44s} {'us per call':>12s}")
    for kind, mode in (("dp", "nearest"), ("dp", "blend"), ("gain_scheduled", "nearest"), ("lqr", "nearest")):
        law = LawFactory(lib, kind, mode).law_for(5, speed)
        us = per_call_us(lambda x: law.lookup([x]), xs)
        print(f"{'TOP -> actions, ' + kind + ' (' + mode + ')':44s} {us:12.1f}")
    law = load_standing_law()
    rates = [(float(x),) for x in np.linspace(0.3, 1.8, 200)]
    print(f"{'stopping step at a TOP, planar: search':44s} "
          f"{per_call_us(lambda x: stopping_search([[x]], law), rates[::10], 1):12.1f}")
    print(f"{'stopping step at a TOP, planar: table':44s} {per_call_us(lambda x: stopping_step(x, law), rates, 1):12.1f}")
    torso_law = load_standing_law(body="torso")
    torso_lib = PolicyLibrary.load(default_policy_dir("torso"))
    eqs = [(p.equilibrium["top_pitch_rate"], p.equilibrium["torso_top_angle"], p.equilibrium["torso_top_rate"])
           for p in torso_lib.policies if p.v <= 10.0]
    tops = [tuple(x) for x in np.random.default_rng(2).uniform([0.3, -0.1, -0.05], [2.2, 0.45, 0.0], (200, 3))]
    print(f"{'stopping step at a TOP, torso: search':44s} "
          f"{per_call_us(lambda *x: stopping_search([x], torso_law), eqs[::3], 1):12.1f}")
    print(f"{'stopping step at a TOP, torso: table':44s} "
          f"{per_call_us(lambda *x: stopping_step(x, torso_law), tops, 1):12.1f}")
    pts = [tuple(p) for p in np.random.default_rng(1).uniform([-0.1, -0.3], [0.1, 0.3], (5000, 2))]
    print(f"{'standing law, one 1 ms tick (lookup)':44s} {per_call_us(law, pts):12.2f}")
    sim = Simulator()
    sim.request_stop(0.5, 0.5, law)
    while sim.mode != "stand":
        sim.advance()
    n = 20000
    t = time.perf_counter()
    for _ in range(n):
        sim.advance()
    print(f"{'simulator tick in stand mode (law + RK4)':44s} {(time.perf_counter() - t) / n * 1e6:12.2f}")
    sim = Simulator()
    sim.set_action(0.5, 0.55)
    t = time.perf_counter()
    k = 0
    while k < n:
        sim.advance()
        if sim.awaiting_action:
            sim.set_action(0.5, 0.55)
        k += 1
    print(f"{'simulator tick walking (baseline)':44s} {(time.perf_counter() - t) / n * 1e6:12.2f}")


if __name__ == "__main__":
    main()
