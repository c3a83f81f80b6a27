# Scene 5 of 12 (05_right_first_high_left): the right gate is lower, so the right hand reaches it first;
# gates high: the first at y = 0.45, the second at y = 0.75; both shifted left by 0.03 from the hands' straight paths (3/4 of a gate width).
# Everything else is the default config (configs/default.yaml).
# Expected (paper, section 5): fixations right gate -> left gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.410, 0.75], [0.450, 0.75]]
    right: [[0.580, 0.45], [0.620, 0.45]]
