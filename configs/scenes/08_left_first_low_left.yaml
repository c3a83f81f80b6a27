# Scene 8 of 12 (08_left_first_low_left): the left gate is lower, so the left hand reaches it first;
# gates low: the first at y = 0.4, the second at y = 0.7; both shifted left by 0.03 from the hands' straight paths (3/4 of a gate width).
# The mirror image (x -> 1 - x) of scene 03 with the shift reversed.
# Everything else is the default config (configs/default.yaml).
# Expected (paper, section 5): fixations left gate -> right gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.300, 0.4], [0.340, 0.4]]
    right: [[0.510, 0.7], [0.550, 0.7]]
