# Scene 12 of 12 (12_left_first_high_right): the left gate is lower, so the left hand reaches it first;
# gates high: the first at y = 0.45, the second at y = 0.75; both shifted right by 0.03 from the hands' straight paths (3/4 of a gate width).
# The mirror image (x -> 1 - x) of scene 05 with the shift reversed.
# Everything else is the default config (configs/default.yaml).
# Expected (paper, section 5): fixations left gate -> right gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.380, 0.45], [0.420, 0.45]]
    right: [[0.550, 0.75], [0.590, 0.75]]
