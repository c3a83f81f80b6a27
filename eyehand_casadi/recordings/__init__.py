"""Human trials beside the model (section 5 of the paper): the data format and its readers, the
check, one event analysis for data and model (pymovements' I-VT / I-DT), the three criteria, a
generator of synthetic human-like recordings, the comparison and its figure (docs/data.md).

Layer: data and analysis (imports the model, the analysis and the simulation's statistics; only
the workflows above import it).  It takes typed objects (settings.py: RecordingSettings,
SceneSettings, made at the typed border pipeline.settings) and reads no config or run directory:
its workflow, eyehand_casadi.pipeline.data, does.  pymovements is imported on first use.
"""
