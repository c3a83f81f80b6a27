# Scene 9 of 12 (09_left_first_low_right): the left gate is lower, so the left hand reaches it first;
# gates low: the first at y = 0.4, the second at y = 0.7; both shifted right by 0.03 from the hands' straight paths (3/4 of a gate width).
# The mirror image (x -> 1 - x) of scene 02 with the shift reversed.
# Everything else is the default config (configs/default.yaml).
# Expected (paper, section 5): fixations left gate -> right gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.360, 0.4], [0.400, 0.4]]
    right: [[0.570, 0.7], [0.610, 0.7]]
