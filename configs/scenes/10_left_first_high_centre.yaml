# Scene 10 of 12 (10_left_first_high_centre): the left gate is lower, so the left hand reaches it first;
# gates high: the first at y = 0.45, the second at y = 0.75; midpoints on the hands' straight paths to the target.
# The mirror image (x -> 1 - x) of scene 04.
# Everything else is the default config (configs/default.yaml).
# Expected (paper, section 5): fixations left gate -> right gate -> target, each between its obstacles.
# Solve all twelve: python scripts/solve_scenes.py
scene:
  gates:
    left: [[0.350, 0.45], [0.390, 0.45]]
    right: [[0.520, 0.75], [0.560, 0.75]]
