# Correlated uncertainty (README, correlated scenes): five cases on the grid of rigid_gates.yaml
# (tau 0.04 s, N 75, belief full, the whole search on the surrogate), each a config entry whose
# `set` makes the case:
#   wide gates (obstacles 0.10 apart) with independent obstacles (the rigid scene's prior variance
#   and drift per coordinate, none of it shared) and rigid (rigid_gates.yaml as it is), the
#   default's narrow gates (0.04 apart) independent and rigid, and the narrow gates with an
#   uncertain registration (scene_offset.yaml).
#   eyehand-sweep sweeps/correlated.yaml --out runs/correlated          (~2-4 min on 2 cores)
#   eyehand-sweep report runs/correlated --docs     (correlated.md/.json, a plane figure per case,
#                                                    the README's correlated table)
job: solve
configs:
  - name: wide_independent
    path: ../configs/scenes/rigid_gates.yaml
    set: [prior.obstacle_variance=1e-3, prior.gate_offset_variance=0, model.sigma_c=0.001, model.sigma_gate=0]
  - name: wide_rigid
    path: ../configs/scenes/rigid_gates.yaml
  - name: narrow_independent
    path: ../configs/scenes/rigid_gates.yaml
    set: ["scene.gates.left=[[0.42, 0.7], [0.46, 0.7]]", "scene.gates.right=[[0.63, 0.4], [0.67, 0.4]]",
          prior.obstacle_variance=1e-3, prior.gate_offset_variance=0, model.sigma_c=0.001, model.sigma_gate=0]
  - name: narrow_rigid
    path: ../configs/scenes/rigid_gates.yaml
    set: ["scene.gates.left=[[0.42, 0.7], [0.46, 0.7]]", "scene.gates.right=[[0.63, 0.4], [0.67, 0.4]]"]
  - name: narrow_scene_offset
    path: ../configs/scenes/scene_offset.yaml
report: correlated
