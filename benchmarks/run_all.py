"""Run every benchmark in this folder, one after the other (``make bench``)."""
import runpy
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
ORDER = ["bench_planar_dp.py", "bench_terrain_dp.py", "bench_torso_dp.py", "bench_roll_dp.py", "bench_leg_mass_dp.py", "bench_controllers.py",
         "bench_ros.py", "bench_sweep.py", "bench_bag.py"]

if __name__ == "__main__":
    for name in ORDER:
        path = HERE / name
        if not path.exists():
            continue
        print(f"\n=== {name} ===", flush=True)
        sys.argv = [str(path)]
        runpy.run_path(str(path), run_name="__main__")
