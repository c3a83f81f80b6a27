# Scene 1 of 12 (01_right_first_low_centre): the right gate is lower, so the right hand reaches it first;
# gates low: the first at y = 0.4, the second at y = 0.7; midpoints on the hands' straight paths to the target.
# Everything else is the default config (configs/default.yaml; this scene is the default's).
# Expected (paper, section 5): fixations right gate -> left gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.420, 0.7], [0.460, 0.7]]
    right: [[0.630, 0.4], [0.670, 0.4]]
