# Regime (paper, section 4.1): a very small obstacle weight.
# Paper: "if it is very small, the hands choose a shorter path that gets dangerously close to the
# obstacle."
# On scene 03 (gates shifted right by 0.03, off the hands' straight paths; its default-weight row is
# in the scenes table), so that a shorter path than the one between the obstacles exists.
cost:
  obstacle_weight: 5.0e-4    # default 0.05
scene:
  gates:
    left: [[0.450, 0.7], [0.490, 0.7]]
    right: [[0.660, 0.4], [0.700, 0.4]]
