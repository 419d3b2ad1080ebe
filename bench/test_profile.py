"""Summarise a profiled test run: where the README's test command spends its compile time.

    SNMAP_TEST_PROFILE=/tmp/prof .venv/bin/python -m pytest -q tests --durations=0 > /tmp/prof.txt
    .venv/bin/python bench/test_profile.py /tmp/prof [N]

Prints the seconds of tracing, lowering and XLA compilation per test module and the N costliest
(module, function) pairs with how many tests paid for them (a function compiled in several tests
of the same shapes is a fixture to share, or a program the persistent cache should have served).
"""

from __future__ import annotations

import collections
import json
import pathlib
import sys


def main(path: str, n: int = 25) -> None:
    per_mod = collections.defaultdict(lambda: collections.Counter())
    per_fun = collections.defaultdict(lambda: [0.0, set()])
    for f in sorted(pathlib.Path(path).glob("*.jsonl")):
        for line in f.read_text().splitlines():
            r = json.loads(line)
            mod = r["test"].split("::")[0]
            for c in r["compile"]:
                per_mod[mod][c["event"]] += c["s"]
                if c["event"] == "backend_compile_duration":
                    acc = per_fun[(mod, c["fun"])]
                    acc[0] += c["s"]
                    acc[1].add(r["test"])
    events = ["jaxpr_trace_duration", "jaxpr_to_mlir_module_duration", "backend_compile_duration"]
    print("| module | trace s | lower s | compile s |\n|---|---|---|---|")
    tot = collections.Counter()
    for mod, c in sorted(per_mod.items(), key=lambda kv: -sum(kv[1].values())):
        print(f"| {mod} | " + " | ".join(f"{c[e]:.0f}" for e in events) + " |")
        tot.update(c)
    print("| all | " + " | ".join(f"{tot[e]:.0f}" for e in events) + " |\n")
    print("| module | function | compile s | tests |\n|---|---|---|---|")
    for (mod, fun), (s, tests) in sorted(per_fun.items(), key=lambda kv: -kv[1][0])[:n]:
        print(f"| {mod} | {fun} | {s:.1f} | {len(tests)} |")


if __name__ == "__main__":
    main(sys.argv[1], *(int(a) for a in sys.argv[2:3]))
