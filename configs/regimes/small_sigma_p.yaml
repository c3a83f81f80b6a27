# Regime (paper, section 4.2): small sigma_p (proprioception reliable), against the pursuit regime
# sigma_h_pursuit_latency.yaml (same sigma_h 0.01 and latency_speed 1.0, sigma_p 1e-4 there).
# Paper: "When [sigma_p] is small, no smooth pursuit will emerge, as the agent has a reliable source
# of information of the hands' positions."
model:
  sigma_h: 0.01
  sigma_p: 1.0e-7
  latency_speed: 1.0
