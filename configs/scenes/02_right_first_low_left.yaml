# Scene 2 of 12 (02_right_first_low_left): the right gate is lower, so the right hand reaches it first;
# gates low: the first at y = 0.4, the second at y = 0.7; both shifted left by 0.03 from the hands' straight paths (3/4 of a gate width).
# Everything else is the default config (configs/default.yaml).
# Expected (paper, section 5): fixations right gate -> left gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.390, 0.7], [0.430, 0.7]]
    right: [[0.600, 0.4], [0.640, 0.4]]
