"""The test command's makespan under pytest-xdist 3.9's `--dist loadfile` scheduling, simulated
from one run's per-test times (docs/performance.md, "Test time"): is the wall time the summed
test time over the workers, or a scheduling tail?

    .venv/bin/python -m pytest -q tests --junitxml=/tmp/j.xml
    python3 bench/xdist_schedule.py /tmp/j.xml

xdist (LoadScopeScheduling) hands each worker one file, then another whenever its pending tests
are 2 or fewer, taking the files by number of tests, most first (`--loadscope-reorder`, its
default). Printed: the 20 costliest files, then the simulated makespan for the files in collection
order, in xdist's order and longest first."""
import sys, xml.etree.ElementTree as ET
from collections import OrderedDict
root = ET.parse(sys.argv[1]).getroot()
tests = []
for tc in root.iter('testcase'):
    f = tc.get('classname').replace('.', '/') + '.py'
    tests.append((f, tc.get('name'), float(tc.get('time'))))
mods = OrderedDict()
for f, n, t in tests:
    mods.setdefault(f, []).append(t)
print('modules', len(mods), 'tests', len(tests), 'sum', round(sum(t for _, _, t in tests)))
for f, ts in sorted(mods.items(), key=lambda kv: -sum(kv[1]))[:20]:
    print(f'{f:40s} {len(ts):3d} {sum(ts):7.1f}')

def simulate(order, workers=2):
    queue = list(order)  # list of modules
    pending = {w: [] for w in range(workers)}  # list of test times queued on worker
    t = {w: 0.0 for w in range(workers)}
    for w in range(workers):
        if queue: pending[w] += mods[queue.pop(0)]
    # event simulation: each worker runs its pending tests in order; after each completion, if pending<=2 assign
    while any(pending.values()):
        w = min((w for w in pending if pending[w]), key=lambda w: t[w] + pending[w][0])
        t[w] += pending[w].pop(0)
        if queue and len(pending[w]) <= 2:
            pending[w] += mods[queue.pop(0)]
    return max(t.values()), t

alpha = sorted(mods)  # collection order (alphabetical files)
count_sorted = sorted(alpha, key=lambda m: -len(mods[m]))  # xdist default reorder (stable)
lpt = sorted(alpha, key=lambda m: -sum(mods[m]))
for name, o in [('alpha', alpha), ('xdist default (by count)', count_sorted), ('LPT by time', lpt)]:
    ms, t = simulate(o)
    print(f'{name:28s} makespan {ms:7.1f}  workers {[round(v) for v in t.values()]}')
