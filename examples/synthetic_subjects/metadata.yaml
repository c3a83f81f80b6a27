format: eyehand-trials/1
synthetic: true
description: 'SYNTHETIC recordings of eyehand-data synthesize (seed 0): a scripted
  agent, not human subjects and not the model'
sampling_rate_hz: 500.0
samples: synthetic_samples.parquet
screen:
  resolution_px:
  - 1920.0
  - 1080.0
  size_cm:
  - 100.0
  - 56.25
  distance_cm: 67.9
  scene_px:
  - 420.0
  - 1080.0
  - 1080.0
scenes:
  default: ../../configs/default.yaml
