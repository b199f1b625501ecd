"""Discrete labels shared by every part of cidjax: ego actions, driver intents, driving styles.

They are `IntEnum`s so that they can be stored in int32 arrays inside jitted code
(`jnp.int32(Action.LANE_KEEP)`) and printed by name on the host.

Lane convention used everywhere: lane 0 is the rightmost lane and lane indices grow to
the left; the lateral coordinate y grows to the left, so LEFT_LANE_CHANGE means
"lane index + 1" and RIGHT_LANE_CHANGE "lane index - 1".
"""

from __future__ import annotations

import enum


class Action(enum.IntEnum):
    """High-level ego action, chosen every 0.25 s (paper IV-B-2)."""

    LANE_KEEP = 0
    LEFT_LANE_CHANGE = 1
    RIGHT_LANE_CHANGE = 2


class Intent(enum.IntEnum):
    """Short-term intent of a driver (paper III-A); same codes as `Action`."""

    LANE_KEEP = 0
    LEFT_LANE_CHANGE = 1
    RIGHT_LANE_CHANGE = 2


class Style(enum.IntEnum):
    """Long-term driving style of a driver (paper III-B)."""

    NORMAL = 0
    LONGITUDINALLY_ERRATIC = 1
    LATERALLY_ERRATIC = 2
    BOTH_ERRATIC = 3


NUM_ACTIONS = len(Action)
NUM_INTENTS = len(Intent)
NUM_STYLES = len(Style)

STEP_SECONDS = 0.25
"""Decision and observation period of the paper (4 Hz)."""

HISTORY_STEPS = 4
"""Length of the pose history the classifiers and the predictor read (1 s)."""


def is_lon_erratic(style):
    """Longitudinally erratic: `style` (a `Style` code, a Python int or an int array of any
    shape) is LONGITUDINALLY_ERRATIC or BOTH_ERRATIC; bool, or a bool array of its shape."""
    return (style == Style.LONGITUDINALLY_ERRATIC) | (style == Style.BOTH_ERRATIC)


def is_lat_erratic(style):
    """Laterally erratic: `style` is LATERALLY_ERRATIC or BOTH_ERRATIC (as `is_lon_erratic`)."""
    return (style == Style.LATERALLY_ERRATIC) | (style == Style.BOTH_ERRATIC)
