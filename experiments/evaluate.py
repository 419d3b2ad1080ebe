"""``snmap evaluate``: run methods on the same episodes, print a paper-style table, write JSON."""

from __future__ import annotations

import argparse

from experiments.flags import add_common, run_of, split_methods
from experiments.run import Run, evaluate_run

__all__ = ["run"]

# the flags that make a run; with --run FILE the file holds them all (but --out)
RUN_FLAGS = ("methods", "params", "paired_with", "episodes", "seed", "seeds", "preset", "scenario", "map",
             "map_resolution", "humans", "humans_react", "humans_model", "observe", "humans_in_view", "batch", "pool",
             "save_episodes", "env", "set")


def run(args) -> int:
    if args.run:
        given = [f for f in RUN_FLAGS if getattr(args, f) != args.defaults[f]]
        if given:
            raise ValueError(f"--run {args.run} holds the whole run; --{given[0].replace('_', '-')} cannot be given with it "
                             "(only --out)")
        r = Run.read(args.run)
        if args.out_given:
            r = r.replace(out=args.out)
    else:
        r = run_of(args, split_methods(args.methods), "evaluate")
    evaluate_run(r)
    return 0


class _Out(argparse.Action):
    def __call__(self, parser, ns, values, option_string=None):
        ns.out = values
        ns.out_given = True


def add_parser(sub):
    p = sub.add_parser("evaluate", help="evaluate methods on the simulator",
                       formatter_class=argparse.ArgumentDefaultsHelpFormatter)
    p.add_argument("--methods", default="astar",
                   help="comma-separated method names, or package.module:factory for a method of your own "
                        "(docs/own_method.md)")
    p.add_argument("--out", default="runs/evaluate", action=_Out, help="output folder")
    p.add_argument("--run", default=None, metavar="FILE",
                   help="run the run a results folder's run.json holds (again, to the same numbers; --out to "
                        "write elsewhere)")
    p.add_argument("--params", action="append", default=[], metavar="DIR|METHOD=DIR",
                   help="trained PPO params (`snmap train-ppo --out DIR`) for ppo / ppo_proximity "
                        "(default: the shipped ones in envs/data/ppo)")
    p.add_argument("--paired-with", default=None, metavar="METHOD",
                   help="also report each method's paired difference from METHOD (same episodes)")
    add_common(p)
    p.set_defaults(func=run, out_given=False)
    p.set_defaults(defaults={f: p.get_default(f) for f in RUN_FLAGS})
