# Scene 4 of 12 (04_right_first_high_centre): the right gate is lower, so the right hand reaches it first;
# gates high: the first at y = 0.45, the second at y = 0.75; midpoints on the hands' straight paths to the target.
# Everything else is the default config (configs/default.yaml).
# Expected (paper, section 5): fixations right gate -> left gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.440, 0.75], [0.480, 0.75]]
    right: [[0.610, 0.45], [0.650, 0.45]]
