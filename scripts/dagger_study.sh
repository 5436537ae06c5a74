#!/usr/bin/env bash
# Does DAgger beat more demonstrations? Quick-profile NetEmb, known family, the same data budget:
# 20 demonstrations, then per round either 10 more demonstrations or 10 DAgger episodes driven by
# the previous round's net and labelled by the demonstrator; every net drives the same TRIALS worlds.
#
#   bash scripts/dagger_study.sh OUT [ROUNDS]     # TRIALS=100 by default; about 15 min on 2 cores
#
# Prints each net's success and, for each pair on the same worlds, McNemar's exact test.
set -euo pipefail
OUT=${1:?usage: dagger_study.sh OUT [ROUNDS]}
ROUNDS=${2:-3}
TRIALS=${TRIALS:-100}
FUSIONNAV=${FUSIONNAV:-$(dirname "$0")/../.venv/bin/fusionnav}
[ -x "$FUSIONNAV" ] || FUSIONNAV=$(command -v fusionnav) || { echo "fusionnav not found: run scripts/setup.sh" >&2; exit 2; }
FUSIONNAV=$(realpath "$FUSIONNAV")
mkdir -p "$OUT" && cd "$OUT"

WORLDS=(--world-param length_m=5,7 --world-param turns=0,1 --camera-hw 90 160)  # the quick profile's
TRAIN=(--model netemb --input-hw 45 80 --model-config '{"trunk_channels":[8,16,32,32],"embed_dim":128,"head_dims":[64,32]}'
       --lr 3e-4 --batch-size 64 --epochs 8 --plateau-patience 2 --early-stopping-patience 3 --mirror 0.5
       --loader-workers 1 --threads 1 --no-progress)
TRIAL=(--family known --trials "$TRIALS" --seed-start 1000000 --workers 2 --threads 1 --no-progress "${WORLDS[@]}")

record() {  # record DATA FIRST_SEED COUNT
  "$FUSIONNAV" sim record --family known --episodes "$3" --seed-start "$2" --workers 2 --noise-probability 0.04 \
    --out "$1" --no-progress "${WORLDS[@]}"
}
train() { [ -f "$2/model.safetensors" ] || "$FUSIONNAV" train "${TRAIN[@]}" --data "$1" --out "$2"; }
trials() { [ -f "trials-$1/trials.csv" ] || "$FUSIONNAV" navigate "$1" "${TRIAL[@]}" --out "trials-$1" > "trials-$1.log"; }

[ -d data-demos-0 ] || record data-demos-0 0 20
train data-demos-0 net-demos-0
cp -rn data-demos-0 data-dagger-0 2>/dev/null || true
ln -sfn net-demos-0 net-dagger-0
for ((k = 1; k <= ROUNDS; k++)); do
  previous=$((k - 1))
  if [ ! -d "data-demos-$k" ]; then rm -rf "data-demos-$k.tmp"; cp -r "data-demos-$previous" "data-demos-$k.tmp"; record "data-demos-$k.tmp" $((10 + 10 * k)) 10
    mv "data-demos-$k.tmp" "data-demos-$k"; fi
  train "data-demos-$k" "net-demos-$k" > "train-demos-$k.log" 2>&1 &
  if [ ! -d "data-dagger-$k" ]; then rm -rf "data-dagger-$k.tmp"; cp -r "data-dagger-$previous" "data-dagger-$k.tmp"
    "$FUSIONNAV" sim dagger "net-dagger-$previous" --family known --episodes 10 --seed-start $((500000 + 10 * previous)) \
      --beta 0.3 --out "data-dagger-$k.tmp" --no-progress "${WORLDS[@]}"
    mv "data-dagger-$k.tmp" "data-dagger-$k"; fi
  train "data-dagger-$k" "net-dagger-$k" > "train-dagger-$k.log" 2>&1
  wait
done

nets=(net-demos-0)
for ((k = 1; k <= ROUNDS; k++)); do nets+=("net-demos-$k" "net-dagger-$k"); done
for net in "${nets[@]}"; do trials "$net"; done

"$(dirname "$FUSIONNAV")/python" - "$ROUNDS" <<'EOF'
import json, sys
from fusionnav.sim.trials import paired_comparison, successes_by_seed

rounds = int(sys.argv[1])
def successes(net):
    with open(f"trials-{net}/trials.json") as f:
        return successes_by_seed(json.load(f))

base = successes("net-demos-0")
print(f"20 demonstrations: {sum(base.values())}/{len(base)}")
for k in range(1, rounds + 1):
    demos, dagger = successes(f"net-demos-{k}"), successes(f"net-dagger-{k}")
    a, b, p = paired_comparison(dagger, demos)
    _, _, p0 = paired_comparison(dagger, base)
    print(f"+{10 * k} episodes: demonstrations {sum(demos.values())}/{len(demos)}, DAgger ({k} round{'s' if k > 1 else ''}) {sum(dagger.values())}/{len(dagger)}; "
          f"DAgger vs demonstrations: {a} worlds only DAgger, {b} only demonstrations, McNemar p = {p:.3f}; "
          f"DAgger vs the 20-demonstration net p = {p0:.3f}")
EOF
