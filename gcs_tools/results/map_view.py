"""The one map convention of every plot of the tools: east to the right, north up, equal scale.

plot_xy.png, the overview (.plots) and plot_shape.png (.corner_plot) all draw
positions with :func:`map_xy` and label the axes MAP_XLABEL, MAP_YLABEL. (The paper's Fig. 3.4(c)
puts its x axis, north for the paper's scenario, horizontal; a map is what the other views and a
chart show.)
"""

from __future__ import annotations

import numpy as np

MAP_XLABEL, MAP_YLABEL = "east (m)", "north (m)"


def map_xy(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(east, north) of NED points (N, >= 2): the map view's x and y."""
    return points[:, 1], points[:, 0]
