# Scene 7 of 12 (07_left_first_low_centre): the left gate is lower, so the left hand reaches it first;
# gates low: the first at y = 0.4, the second at y = 0.7; midpoints on the hands' straight paths to the target.
# The mirror image (x -> 1 - x) of scene 01.
# Everything else is the default config (configs/default.yaml).
# Expected (paper, section 5): fixations left gate -> right gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.330, 0.4], [0.370, 0.4]]
    right: [[0.540, 0.7], [0.580, 0.7]]
