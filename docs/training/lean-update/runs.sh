#!/bin/bash
# Old against new learner: push, fast-overlap with 4 envs, 6 minutes of wall-clock, seeds
# 0-2, one run at a time (old and new alternating), then 100 held-out episodes each.
#   usage: runs.sh OLD_SRC NEW_SRC OUT
set -u
OLD=$1; NEW=$2; OUT=$3; mkdir -p "$OUT"
E=${ESDRL:-esdrl}
export MUJOCO_GL=egl
for S in 0 1 2; do
  for V in old new; do
    if [ $V = old ]; then SRC=$OLD; else SRC=$NEW; fi
    R=$OUT/$V-seed$S
    echo "== $V seed $S start $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg)"
    PYTHONPATH=$SRC nice -n 5 $E train push --preset fast-overlap --set n_envs=4 --max-minutes 6 --seed $S --out $R --no-progress > $R.train.txt 2>&1
    echo "   train rc $? end $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg)"
    PYTHONPATH=$SRC nice -n 5 $E eval $R --episodes 100 --seed 1 --json > $R.eval.json 2>&1
    echo "   eval rc $? $(date -u +%H:%M:%S): $(tail -c 300 $R.eval.json | tr '\n' ' ')"
  done
done
