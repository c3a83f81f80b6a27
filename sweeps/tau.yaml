# Does the plan converge as the time step tau -> 0?  The default config solved (its search and
# DDP) at four time steps over the same 3 s horizon (N = 3 s / tau), one cell per tau.
#   eyehand-sweep sweeps/tau.yaml --out runs/tau              (the tau 0.005 cell, N 600, dominates)
#   eyehand-sweep report runs/tau --docs                      (tau.md: the table and the criteria; README's tau table)
job: solve
base: ../configs/default.yaml
axes:
  horizon.tau: [0.04, 0.02, 0.01, 0.005]
  horizon.N: [75, 150, 300, 600]
combine: zip
set: [horizon.refine_levels=0]  # each cell the search at its own step alone (eyehand-solve now refines: docs/convergence.md)
report: tau
