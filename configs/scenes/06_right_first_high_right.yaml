# Scene 6 of 12 (06_right_first_high_right): the right gate is lower, so the right hand reaches it first;
# gates high: the first at y = 0.45, the second at y = 0.75; both shifted right by 0.03 from the hands' straight paths (3/4 of a gate width).
# Everything else is the default config (configs/default.yaml).
# Expected (paper, section 5): fixations right gate -> left gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.470, 0.75], [0.510, 0.75]]
    right: [[0.640, 0.45], [0.680, 0.45]]
