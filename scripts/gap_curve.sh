#!/bin/sh
# Success against the free gap between a gate's squares (docs/results/closed-loop.md), at N 40:
#   sh scripts/gap_curve.sh mean|expected [trials] [policy]
# The squares' half-width is scene.obstacle_size (0.012): centres gap + 0.024 apart, each gate
# centred where the default scene centres it.  Writes runs/gap-NOISE-POLICY-GAP/ and prints the last line.
NOISE=${1:-mean}
TRIALS=${2:-1000}
POLICY=${3:-gate_feedback}
for gap in 0.016 0.024 0.032 0.05; do
  l=$(python3 -c "c = $gap + 0.024; print(f'[[{0.44 - c / 2:.4f}, 0.7], [{0.44 + c / 2:.4f}, 0.7]]')")
  r=$(python3 -c "c = $gap + 0.024; print(f'[[{0.65 - c / 2:.4f}, 0.4], [{0.65 + c / 2:.4f}, 0.4]]')")
  out=runs/gap-$NOISE-$POLICY-$gap
  eyehand-simulate --config configs/default.yaml --set horizon.N=40 --set horizon.tau=0.075 --set horizon.refine_levels=0 \
    --set model.observation_noise=$NOISE --set "scene.gates={left: $l, right: $r}" \
    --set world.model=rigid --set world.drift=false --set simulate.workers=1 --policy "$POLICY" --trials "$TRIALS" \
    --out "$out" --overwrite --quiet --no-figures > "$out.log" 2>&1
  echo "gap $gap: $(grep "^failure" "$out.log")"
done
