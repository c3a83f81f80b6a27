# Regime (paper, section 4.1): too small a target weight.
# Paper: "if the target cost is not big enough compared to the hands' action cost, the hands do not
# reach the target; increasing the target cost fixes the problem, and increasing it even more makes
# no difference".
cost:
  target_weight: 0.3         # default 1500; a hand moving 0.85 in 3 s costs ~0.24 in action
