"""How a run's scene looks: colours, sizes and fixed scales, shared by every viewer adapter.

All scales are fixed (not relative to the run's best ε or largest force), so that the batches of a
live view look like the replay's single batch. Colours are mid-luminance, so that they read on the
viewers' light and dark themes alike.
"""

from __future__ import annotations

import numpy as np

EPSILON_SCALE = (0.01, 0.04, 0.1)
"""ε at the orange, green and blue stops of the feasible-grasp colour scale (0.01 is min_GWS)."""
EPSILON_COLOURS = np.array([[235, 120, 20], [30, 170, 60], [30, 110, 220]], float)
FORCE_ARROW_M_PER_N = 0.002
"""Length of a contact force arrow per newton of normal force (m/N), clipped to [5 mm, 5 cm]."""
FORCE_ARROW_RANGE = (0.005, 0.05)

INFEASIBLE_COLOUR = (210, 210, 220, 120)
DIVERGED_COLOUR = (225, 80, 80, 130)
ACCEPTED_COLOUR = (60, 120, 230, 220)
CHAIN_COLOUR = (150, 70, 210, 220)
STATE_COLOUR = (210, 40, 170, 255)
Z_COLOUR = (200, 60, 200, 160)
OBJECT_COLOUR = (205, 180, 150, 255)
RIM_COLOUR = (220, 30, 30, 255)
PALM_COLOUR = (110, 110, 125, 255)
PROPOSED_PALM_COLOUR = (110, 110, 125, 110)  # the palm at the proposal, before the approach moved it
APPROACH_COLOUR = (240, 170, 40, 255)  # the approach: proposed → executed grasp frame
FINGER_COLOUR = (150, 150, 165, 255)
FINGER_FEASIBLE_COLOUR = (40, 180, 90, 255)
FINGER_COLOURS = {
    "thumb": (230, 80, 60),
    "finger_1": (60, 140, 230),
    "finger_2": (240, 180, 40),
    "palm": (160, 160, 160),
}
SERIES_COLOURS = {
    "temperature": (230, 120, 30),
    "chain_log_density": (60, 120, 230),
    "proposal_log_density": (140, 140, 150),
    "acceptance_rate": (120, 60, 200),
    "feasible_count": (20, 170, 70),
}

# Sizes (m) for grasp runs; analytic runs scale them by the spread of their states.
PROPOSAL_RADIUS = 0.0025
FEASIBLE_RADIUS = 0.007
CHAIN_RADIUS = 0.0012
STATE_RADIUS = 0.006
Z_RADIUS = 0.002
RIM_RADIUS = 0.0025
FINGER_RADIUS = 0.008
APPROACH_RADIUS = 0.002
CONTACT_RADIUS = 0.006
ARROW_RADIUS = 0.002


def epsilon_colours(epsilon: np.ndarray) -> np.ndarray:
    """RGB of feasible grasps on the fixed ε scale :data:`EPSILON_SCALE` (orange → green → blue)."""
    stops = np.asarray(EPSILON_SCALE)
    e = np.clip(np.asarray(epsilon, float), stops[0], stops[-1])
    return np.stack([np.interp(e, stops, EPSILON_COLOURS[:, k]) for k in range(3)], axis=1).astype(np.uint8)
