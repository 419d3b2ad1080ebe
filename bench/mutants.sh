#!/usr/bin/env bash
# Run mutmut 2.5.1's mutants of one file one at a time (docs/performance.md, "What the tests catch").
# mutmut's own `run` stops on some files with "Attribute Mutant.line is required"; this loop only
# asks it for the mutants (`mutmut apply N`) and records pytest's exit code per mutant:
# 0 survived; any other code killed: 1 a test failed, 2 or 4 collection or a conftest failed (the
# module no longer imports: loud), 124 the run passed the 600 s timeout (a hang).
#
#   git clone -q . /tmp/mut && cd /tmp/mut
#   /tmp/mmvenv/bin/mutmut run --paths-to-mutate F --runner true   # fills .mutmut-cache; Ctrl-C once it checks
#   bash bench/mutants.sh /tmp/mut F /tmp/F.tsv tests/test_x.py [more pytest args]
#
# A second pass, after tests were added for the survivors: a clone of the new commit (the mutated
# file unchanged, so the same mutant ids), its cache filled as above, and an OUT that starts as the
# first pass's killed rows (awk -F'\t' '$2 != 0' first.tsv > second.tsv): only the survivors run.
# Resumes: mutants already in OUT are skipped. SHARD=k/n: only the mutants whose position in the
# list is k modulo n (n clones of the project, one per core, each with its own OUT, share a file).
# MUTMUT (default /tmp/mmvenv/bin/mutmut), PY (default the project's .venv python).
# Lines marked `# pragma: no mutate` in the clone get no mutants.
set -u
D=$1; F=$2; OUT=$3; shift 3
MUTMUT=${MUTMUT:-/tmp/mmvenv/bin/mutmut}
PY=${PY:-$D/.venv/bin/python}
cd "$D"
# mutmut rewrites its cache on `apply`, and a run killed with a mutant applied has lost mutants
# from it: keep the filled cache aside and give every `apply` a fresh copy of it
[ -f "$D/.mutmut-cache.orig" ] || cp "$D/.mutmut-cache" "$D/.mutmut-cache.orig"
ids=$(python3 -c "
import sqlite3; c = sqlite3.connect('file:$D/.mutmut-cache.orig?mode=ro', uri=True)
k, n = map(int, '${SHARD:-0/1}'.split('/'))
print(' '.join(str(r[0]) for j, r in enumerate(c.execute('select id from Mutant order by id')) if j % n == k))")
# the original from git, not the working file: a run killed with a mutant applied leaves it mutated
# (a restart that copied it would apply every later mutant on top of that one)
git -C "$D" show "HEAD:$F" > "$OUT.orig"
for i in $ids; do
  grep -q "^$i	" "$OUT" 2>/dev/null && continue
  cp "$OUT.orig" "$F"
  cp "$D/.mutmut-cache.orig" "$D/.mutmut-cache"
  "$MUTMUT" apply "$i" > /dev/null 2>&1 || { printf '%s\tnull\n' "$i" >> "$OUT"; continue; }
  # a same-size mutant written within the second of the original would otherwise run its bytecode
  find "$D" -name __pycache__ -not -path "*/.venv/*" -exec rm -rf {} + 2>/dev/null
  env PYTHONDONTWRITEBYTECODE=1 PYTHONPATH="$D" timeout 600 "$PY" -m pytest -q -x -p no:cacheprovider -o addopts= "$@" \
    > /dev/null 2>&1
  printf '%s\t%s\t%s\n' "$i" "$?" "$(diff "$OUT.orig" "$F" | grep '^>' | head -1 | cut -c3-200)" >> "$OUT"
done
cp "$OUT.orig" "$F"
echo "killed $(awk -F'\t' '$2!=0 && $2!="null"' "$OUT" | wc -l), survived $(awk -F'\t' '$2==0' "$OUT" | wc -l), null $(awk -F'\t' '$2=="null"' "$OUT" | wc -l)"
