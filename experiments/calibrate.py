"""Human-density calibration of a preset: the human-blind A*'s SR / H_Coll / Final per seed.

``python -m experiments.calibrate --preset P --area 35,25 --on-path 0.3 --episodes 512 --seeds 0,1,2``
prints one JSON line per (area, on_path, seed). Only the density (free m^2 per human) and the
share of waypoints drawn near the robot's path are varied; the kinematics stay the preset's.
"""

from __future__ import annotations

import argparse
import json
import sys
import time


def main(argv=None):
    from experiments.hosts import use_both_cores

    use_both_cores()
    p = argparse.ArgumentParser(prog="python -m experiments.calibrate")
    p.add_argument("--preset", default="socialnav_map")
    p.add_argument("--scenario", default="apartments")
    p.add_argument("--area", default="35", help="comma-separated free m^2 per human")
    p.add_argument("--on-path", default="0.3", help="comma-separated on-path waypoint probabilities")
    p.add_argument("--episodes", type=int, default=512)
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--method", default="astar")
    a = p.parse_args(argv)

    from envs.metrics import aggregate
    from experiments.run import EnvSpec, Run, evaluate_run

    for area in [float(x) for x in a.area.split(",")]:
        for onp in [float(x) for x in a.on_path.split(",")]:
            env = EnvSpec(preset=a.preset, scenario=a.scenario,
                          env=(f"humans.area_per_human_m2={area}", f"humans.on_path_prob={onp}"))
            for seed in [int(s) for s in a.seeds.split(",")]:
                t = time.time()
                res = evaluate_run(Run(env=env, methods=(a.method,), episodes=a.episodes, seeds=(seed,), batch=64),
                                   progress="none", verbose=False)
                agg = aggregate(res.per[a.method])
                row = {"preset": a.preset, "method": a.method, "area_per_human_m2": area, "on_path_prob": onp,
                       "seed": seed, "episodes": a.episodes, "wall_s": round(time.time() - t, 1),
                       "redrawn": int((res.raw[a.method]["redraws"] > 0).sum()),
                       **{k: round(100 * agg[k]["mean"], 2) for k in ("SR", "SPL", "PSC", "H_Coll", "Final")},
                       "steps": round(agg["steps"]["mean"], 1)}
                print(json.dumps(row), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
