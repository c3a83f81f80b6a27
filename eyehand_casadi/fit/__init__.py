"""eyehand-fit: the model's parameters from behaviour (docs/fit.md)."""
