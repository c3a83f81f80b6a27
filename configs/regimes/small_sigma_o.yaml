# Regime (paper, section 4.2): small sigma_o (peripheral vision good).
# Paper: "When [sigma_o] is small, saccades will be inhibited, as peripheral vision provides
# observations that are good enough."
model:
  sigma_o: 1.0e-5            # default 5e-4: 50 times better peripheral vision
