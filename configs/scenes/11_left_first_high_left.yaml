# Scene 11 of 12 (11_left_first_high_left): the left gate is lower, so the left hand reaches it first;
# gates high: the first at y = 0.45, the second at y = 0.75; both shifted left by 0.03 from the hands' straight paths (3/4 of a gate width).
# The mirror image (x -> 1 - x) of scene 06 with the shift reversed.
# Everything else is the default config (configs/default.yaml).
# Expected (paper, section 5): fixations left gate -> right gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.320, 0.45], [0.360, 0.45]]
    right: [[0.490, 0.75], [0.530, 0.75]]
