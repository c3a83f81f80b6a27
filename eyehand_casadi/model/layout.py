"""Names and indices of the 17-dimensional state and the 6-dimensional action (paper, section 3.1).

State s = [hand1 xy, hand2 xy, gaze xy, k, target xy, obstacle1..4 xy].  Hand 1 is the left hand
and passes the left gate (obstacles 1 and 2); hand 2 is the right hand and passes the right gate
(obstacles 3 and 4).  Gaze and k carry no uncertainty; the other 14 coordinates (7 planar
elements) do.
"""
from __future__ import annotations

import numpy as np

NX_MEAN = 17
NU = 6

STATE_NAMES = (
    "hand1_x", "hand1_y", "hand2_x", "hand2_y", "gaze_x", "gaze_y", "k",
    "target_x", "target_y",
    "obstacle1_x", "obstacle1_y", "obstacle2_x", "obstacle2_y",
    "obstacle3_x", "obstacle3_y", "obstacle4_x", "obstacle4_y",
)
CONTROL_NAMES = ("hand1_dx", "hand1_dy", "hand2_dx", "hand2_dy", "gaze_dx", "gaze_dy")

# Planar elements: name -> index of its x coordinate in the state (y follows).
HAND1, HAND2, GAZE, K, TARGET = 0, 2, 4, 6, 7
OBSTACLES = (9, 11, 13, 15)
# The 7 uncertain elements, in the order of the variance vector.
UNCERTAIN_ELEMENTS = ("hand1", "hand2", "target", "obstacle1", "obstacle2", "obstacle3", "obstacle4")
UNCERTAIN_STATE_INDEX = (HAND1, HAND2, TARGET) + OBSTACLES  # x index of each uncertain element
# The 14 uncertain coordinates as indices into the state, in variance-vector order.
UNCERTAIN_COORDS = tuple(i + c for i in UNCERTAIN_STATE_INDEX for c in (0, 1))
VARIANCE_NAMES = tuple(f"var_{STATE_NAMES[i]}" for i in UNCERTAIN_COORDS)
N_UNCERTAIN = len(UNCERTAIN_COORDS)  # 14
N_ELEMENTS = len(UNCERTAIN_ELEMENTS)  # 7

# Gates: (name, hand index in the state, obstacle pair as state indices).
GATES = (
    ("left", HAND1, (OBSTACLES[0], OBSTACLES[1])),
    ("right", HAND2, (OBSTACLES[2], OBSTACLES[3])),
)
# Element index (into UNCERTAIN_ELEMENTS) of each hand and obstacle, for variance look-ups.
ELEMENT_OF_HAND = (0, 1)
ELEMENT_OF_TARGET = 2
ELEMENT_OF_OBSTACLE = (3, 4, 5, 6)

# Elements that share a common uncertain offset in the correlated scenes (config
# prior.gate_offset_variance / model.sigma_gate: each gate's two obstacles, a rigid gate;
# prior.scene_offset_variance / model.sigma_scene: target and obstacles, the display's registration
# relative to the hands).
GATE_ELEMENTS = ((3, 4), (5, 6))
SCENE_ELEMENTS = (2, 3, 4, 5, 6)


def shared_offset_covariance(gate_variance: float, scene_variance: float):
    """14 x 14 covariance (variance-vector order) of the shared offsets: an offset o ~ N(0, v I_2)
    added to every element of a group contributes v J J^T, J (14 x 2) stacking one I_2 per element."""
    C = np.zeros((N_UNCERTAIN, N_UNCERTAIN))
    for v, groups in ((gate_variance, GATE_ELEMENTS), (scene_variance, (SCENE_ELEMENTS,))):
        for group in groups:
            J = np.zeros((N_UNCERTAIN, 2))
            for e in group:
                J[2 * e:2 * e + 2] = np.eye(2)
            C += v * J @ J.T
    return C
