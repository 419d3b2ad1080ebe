#!/usr/bin/env bash
# The long runs the docs cite that are not finished, in the order they are wanted. Every command
# resumes from the points it finds in its --out folder (a point per method and seed, or per sweep
# point), so this script can be killed at any moment and started again; a finished command loads
# everything and rewrites its tables in seconds. CPU hours are for the 2-core machine, idle.
#
#   nohup nice -n 10 bash bench/long_runs.sh > long_runs.log 2>&1 &
#
# Commit docs/results/<folder>/points as they land: a point that lives only on one machine is lost.
set -u
cd "$(dirname "$0")/.."
S="${SNMAP:-.venv/bin/snmap}"
R=docs/results

# #22 SocialNav-Map+ on the replayed crowds (a must-show; about 10 minutes a scene)
for sc in zara1 hotel eth; do
  $S evaluate --methods socialnav_map,socialnav_map_plus --paired-with socialnav_map \
    --scenario ethucy:envs/data/ethucy/$sc --episodes 500 --out $R/replay-plus/$sc
done
# #21 Table II for both full methods, 3,000 paired episodes each (the socialnav_map half and the
# released seed 0 point are committed; about 19 more points of 10-15 minutes, then the mechanism)
$S ablation --method socialnav_map,socialnav_map/released --episodes 1000 --seeds 3 --mechanism 256 --out $R/table2
# #22 the turning switches' check on development seed 101 (docs/design.md, "SocialNav-Map+", "Turning";
# about 10-15 minutes each on the idle 2 cores)
$S evaluate --methods socialnav_map_plus --seed 101 --episodes 512 --out $R/dev-turning/seed101
$S evaluate --methods socialnav_map_plus/no_turn_lock --set safe_turn_toward=true --seed 101 --episodes 512 \
  --out $R/dev-turning/seed101-both
# #21 Figure 4 under the paper's literal fusion (w_base 1, every point blended): 99 points x 256 (~2.7 h)
$S sweep --set w_base=1.0 --set fusion_points=100 --episodes 256 --out $R/figure4_full_fusion
# #25 the human models (the walkers' row is table1_socialnav_map; pair across folders with snmap compare)
for m in social_force orca; do
  $S evaluate --humans-model $m --methods astar,orca,socialnav_map,socialnav_map_plus --episodes 1000 --seeds 3 \
    --paired-with socialnav_map --out $R/humans-$m
done
# #25 the observation tiers
for o in fov noisy; do
  $S evaluate --observe $o --methods astar,orca,socialnav_map,socialnav_map_plus --episodes 1000 --seeds 3 \
    --paired-with socialnav_map --out $R/observe-$o
done
# #22 SocialNav-Map+ on the other presets (about 1.5 h each)
for p in falcon fast_crowd; do
  $S evaluate --preset $p --methods astar,orca,socialnav_map,socialnav_map_plus --episodes 1000 --seeds 3 \
    --paired-with socialnav_map --out $R/table1_$p
done
# #22 SocialNav-Map+'s own ablation
$S ablation --method socialnav_map_plus --episodes 1000 --seeds 3 --out $R/ablation_plus
