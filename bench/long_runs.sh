#!/usr/bin/env bash
# The long runs the docs cite, in the order they were wanted (all finished and committed by
# session 30: a rerun loads their points and rewrites the tables). Every command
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

# #22 SocialNav-Map+ with its turning (turn lock off, waits toward the path; adopted in session 25)
# on every row it had before; socialnav_map_plus/locked is the method as first shipped, whose
# points are committed under that name (the same digests), so those rows load.
# Table I's row (3,000 episodes, about 40 minutes on the idle 2 cores):
$S evaluate --methods astar,orca,orca_falcon,socialnav_map,socialnav_map_plus,socialnav_map_plus/locked --episodes 1000 \
  --seeds 3 --paired-with socialnav_map --out $R/table1_socialnav_map
# the replayed crowds (a must-show; about 5 minutes a scene)
for sc in zara1 hotel eth; do
  $S evaluate --methods socialnav_map,socialnav_map_plus,socialnav_map_plus/locked --paired-with socialnav_map \
    --scenario ethucy:envs/data/ethucy/$sc --episodes 500 --out $R/replay-plus/$sc
done
# without humans (the turn lock acts without them; 2-11 minutes each)
$S evaluate --methods astar,socialnav_map,socialnav_map_plus,socialnav_map_plus/locked --humans 0 --episodes 1000 \
  --paired-with socialnav_map --out $R/nohumans-plans/apartments
$S evaluate --methods astar,socialnav_map_plus,socialnav_map_plus/locked --scenario buildings --humans 0 --episodes 500 \
  --out $R/nohumans-plans/buildings
for pl in corridors offices l_hall; do
  $S evaluate --methods astar,socialnav_map_plus,socialnav_map_plus/locked --humans 0 --episodes 500 \
    --map envs/data/plans/$pl.png --map-resolution 0.05 --out $R/nohumans-plans/$pl
done
# the turning switches' development measurements (docs/design.md, "Turning"; committed points, load
# in seconds): seed 100 chose them, seed 101 checked them
$S evaluate --methods socialnav_map_plus/locked,socialnav_map_plus/no_turn_toward,socialnav_map_plus/turn_lock,socialnav_map_plus \
  --paired-with socialnav_map_plus/locked --seed 100 --episodes 512 --out $R/dev-turning/seed100
$S evaluate --methods socialnav_map_plus/locked,socialnav_map_plus --paired-with socialnav_map_plus/locked --seed 101 \
  --episodes 512 --out $R/dev-turning/seed101
# #21 Table II for both full methods, 3,000 paired episodes each, with the mechanism (complete and
# committed: loads every point and rewrites docs/results/table2 in about 20 s)
$S ablation --method socialnav_map,socialnav_map/released --episodes 1000 --seeds 3 --mechanism 256 --out $R/table2
# #21 Figure 4 under the paper's literal fusion (w_base 1, every point blended): 99 points x 256 (~2.7 h)
$S sweep --set w_base=1.0 --set fusion_points=100 --episodes 256 --out $R/figure4_full_fusion
# #22 SocialNav-Map+ on the other presets (about 1.5 h each)
for p in falcon fast_crowd; do
  $S evaluate --preset $p --methods astar,orca,orca_falcon,socialnav_map,socialnav_map_plus --episodes 1000 --seeds 3 \
    --paired-with socialnav_map --out $R/table1_$p
done
# #22 SocialNav-Map+'s own ablation (its full method's points are Table I's: the same environment,
# episodes and digest, so they are copied in rather than run again)
mkdir -p $R/ablation_plus/points && cp -n $R/table1_socialnav_map/points/socialnav_map_plus-seed*.npz $R/ablation_plus/points/
$S ablation --method socialnav_map_plus --episodes 1000 --seeds 3 --out $R/ablation_plus
# #25 the observation tiers
for o in fov noisy; do
  $S evaluate --observe $o --methods astar,orca,socialnav_map,socialnav_map_plus --episodes 1000 --seeds 3 \
    --paired-with socialnav_map --out $R/observe-$o
done
# #25 the human models (the walkers' row is table1_socialnav_map; pair across folders with snmap compare)
for m in social_force orca; do
  $S evaluate --humans-model $m --methods astar,orca,socialnav_map,socialnav_map_plus --episodes 1000 --seeds 3 \
    --paired-with socialnav_map --out $R/humans-$m
done
