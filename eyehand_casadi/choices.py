"""The choice lists of the config that name parts above the config's floor (solvers, executors,
closed-loop policies): defined here once, on the lowest floor, so that the config's schema offers
them without importing the solvers or the simulation, which import them from here."""
from __future__ import annotations

METHODS = ("ddp", "ilqr")                 # full second-order DDP | Gauss-Newton iLQR
REGULARIZATIONS = ("quu", "vxx")          # Quu + mu I | V'xx + mu I
BACKENDS = ("compiled", "numpy")          # the DDP iteration in generated C | the numpy reference
NLP_SOLVERS = ("ipopt", "fatrop")         # multiple-shooting NLP solvers
SOLVERS = METHODS + NLP_SOLVERS           # every local solver of the package
EXECUTORS = ("local", "dask")             # where the search's starts and the trials run
POLICIES = ("open_loop", "feedback", "mean_feedback", "gate_feedback", "replan")  # how a plan is executed in the closed loop
DETECTIONS = ("ivt", "idt")              # eyehand-data's fixation detectors (pymovements' names)
VELOCITY_METHODS = ("smooth", "neighbors", "preceding")  # its gaze-velocity estimates
FIT_STATISTICS = ("order", "right_gate", "left_gate", "target", "hand1", "hand2", "lead")  # eyehand-fit's groups (fit/statistics.py)
WORLD_MODELS = ("independent", "rigid", "nominal", "scene")  # the closed loop's true worlds (simulation/worlds.py)
