# The experiment's 12 gate arrangements (paper, section 5), each configs/scenes/NN_*.yaml solved
# with eyehand-solve's pipeline (the gaze-schedule search and DDP), one cell per scene.
#   eyehand-sweep sweeps/scenes.yaml --out runs/scenes      (add --resume to continue)
#   eyehand-sweep report runs/scenes --docs                  (gallery, tables, README's scenes table)
job: solve
configs:
  - ../configs/scenes/[0-9][0-9]_*.yaml
report: scenes
