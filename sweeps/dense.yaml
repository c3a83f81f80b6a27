# The search against a dense random one (the job `dense`, studies/dense.py): on the
# 12 shipped scenes and 10 random scenes (eyehand_casadi.scenes.random_scenes(0, 10)), the
# config's search and 200 random starts, the timing of the dense search's 3 best plans refined.
#   eyehand-sweep sweeps/dense.yaml --out runs/dense           (~30 min on 2 cores)
#   eyehand-sweep report runs/dense                            (dense.md: the table and the departure fit)
job: dense
options: {starts: 200}
configs:
  - ../configs/scenes/[0-9][0-9]_*.yaml
random_scenes: {seed: 0, count: 10}
report: dense
