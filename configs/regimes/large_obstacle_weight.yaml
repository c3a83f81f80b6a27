# Regime (paper, section 4.1): a very large obstacle weight.
# Paper: "when it is very big (relative to the hand action cost), the hands increase their velocity
# as they pass between the obstacles".
# On scene 03 (gates shifted right by 0.03, off the hands' straight paths; its default-weight row is
# in the scenes table), so that the path through a gate is not also the shortest one.
cost:
  obstacle_weight: 5.0       # default 0.05
  obstacle_substeps: 4       # faster hands: more points per step against tunnelling (default 2)
scene:
  gates:
    left: [[0.450, 0.7], [0.490, 0.7]]
    right: [[0.660, 0.4], [0.700, 0.4]]
