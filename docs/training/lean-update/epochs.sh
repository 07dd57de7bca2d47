#!/bin/bash
# Old against new learner by env steps alone: push, fast-overlap with 4 envs, a fixed
# number of epochs (5,000 env steps each), seeds 0-2, then 100 held-out episodes each.
# A run's result depends only on its seed (the collector pipeline is fixed by the
# schedule), so the old and new run of a seed go side by side; their wall-clock means
# nothing here.
#   usage: epochs.sh OLD_SRC NEW_SRC OUT EPOCHS
set -u
OLD=$1; NEW=$2; OUT=$3; EPOCHS=$4; mkdir -p "$OUT"
E=${ESDRL:-esdrl}
export MUJOCO_GL=egl
for S in 0 1 2; do
  echo "== seed $S start $(date -u +%H:%M:%S) load $(cut -d' ' -f1-3 /proc/loadavg)"
  for V in old new; do
    if [ $V = old ]; then SRC=$OLD; else SRC=$NEW; fi
    R=$OUT/$V-seed$S
    ( PYTHONPATH=$SRC nice -n 5 $E train push --preset fast-overlap --set n_envs=4 --epochs $EPOCHS --seed $S --out $R --no-progress > $R.train.txt 2>&1
      PYTHONPATH=$SRC nice -n 5 $E eval $R --episodes 100 --seed 1 --json > $R.eval.json 2>&1 ) &
  done
  wait
  echo "   end $(date -u +%H:%M:%S): $(for V in old new; do tail -c 120 $OUT/$V-seed$S.eval.json | tr '\n' ' '; done)"
done
