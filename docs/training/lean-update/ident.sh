#!/bin/bash
# Same seed, same bits? Four short training runs with the sources in SRC; prints the sha256
# (first 16 hex digits) of each run's policy.safetensors and of its checkpoint's
# model.safetensors (all networks and Adam moments).
#   usage: [PRE=DIR] ident.sh SRC OUT   (SRC: a src/ folder of esdrl, e.g. from `git archive`;
#   DIR goes first on PYTHONPATH: old-numerics/ with ESDRL_OLD_NUMERICS=1 puts foreach Adam
#   and the torch actor back)
set -e
SRC=$1; OUT=$2
export PYTHONPATH=${PRE:+$PRE:}$SRC MUJOCO_GL=egl
rm -rf "$OUT"; mkdir -p "$OUT"
E=${ESDRL:-esdrl}
nice -n 5 $E train push --preset fast --epochs 2 --out $OUT/fast --seed 0 --no-progress >/dev/null
nice -n 5 $E train push --preset fast-overlap --epochs 2 --out $OUT/overlap --seed 0 --no-progress >/dev/null
nice -n 5 $E train push --preset fast-overlap --epochs 1 --set n_envs=4 --set n_step=3 --out $OUT/overlap4 --seed 1 --no-progress >/dev/null
nice -n 5 $E train push --preset paper --epochs 1 --set episodes_per_epoch=10 --set updates_per_cycle=20 --out $OUT/paper --seed 0 --no-progress >/dev/null
for r in fast overlap overlap4 paper; do
  echo "$r policy $(sha256sum < $OUT/$r/policy.safetensors | cut -c1-16) model $(sha256sum < $OUT/$r/checkpoint-*/model.safetensors | cut -c1-16)"
done
