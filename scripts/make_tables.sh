#!/usr/bin/env bash
# The shipped results behind `fbc report --table 2` and `--table 4` for one domain's newest model:
# every task of the domain × budgets 50 / 100 / 150 × calibration seeds, 30 calibration episodes and 10 fresh
# evaluation episodes each; at budget 100 also FB and FB(z_r − z_c) on the same fresh episodes (--compare).
#
#   bash scripts/make_tables.sh DOMAIN [REGISTRY] [SEEDS]     e.g. bash scripts/make_tables.sh maze checkpoints "0 1 2"
#
# Each run is an ordinary `fbc calibrate`; results land in the registry like any other (docs/results.md).
set -euo pipefail
domain="${1:?domain: walker, quadruped or maze}"
registry="${2:-checkpoints}"
seeds="${3:-0 1 2}"
tasks=$(fbc tasks --domain "$domain" --json | python -c "import json,sys; print(' '.join(t['task'] for t in json.load(sys.stdin)['tasks']))")
for task in $tasks; do
  for seed in $seeds; do
    for budget in 100 50 150; do
      compare=""
      [ "$budget" = 100 ] && compare="--compare"
      fbc calibrate --task "$task" --budget "$budget" --episodes 30 --eval-episodes 10 --seed "$seed" $compare \
        --registry "$registry" --json > /dev/null
      echo "done $task seed $seed budget $budget" >&2
    done
  done
done
