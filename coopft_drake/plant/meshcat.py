"""A Meshcat view of the station: a MeshcatVisualizer on its scene graph, seen from above (the plane the
arms move in). Used by :func:`coopft_drake.plant.station.make_station` and by the replay of
coopft_drake.simulation.visualization."""

import numpy as np
from pydrake.geometry import Meshcat, MeshcatVisualizer, MeshcatVisualizerParams, Role
from pydrake.math import RigidTransform, RotationMatrix
from pydrake.systems.framework import DiagramBuilder

VIEW_ASPECT = 4.0 / 3.0
"""Width / height of the window the top-down view is laid out for."""
VIEW_MARGIN = 0.05
"""[m] around the arms' reach in the top-down view."""
VISUALIZER_NAME = "meshcat_visualizer"


def top_down_view(geometry) -> tuple:
    """(center (x, y), half width, half height) [m] of a VIEW_ASPECT view holding every arm's reach
    (base +- total link length)."""
    reach = float(np.sum(geometry.link_lengths)) + VIEW_MARGIN
    xy = geometry.bases[:, :2]
    lo, hi = xy.min(axis=0) - reach, xy.max(axis=0) + reach
    half_x, half_y = 0.5 * (hi - lo)
    half_y = max(float(half_y), float(half_x) / VIEW_ASPECT)
    return 0.5 * (lo + hi), half_y * VIEW_ASPECT, half_y


def set_top_down(meshcat: Meshcat, geometry) -> None:
    """Meshcat's 2-D render mode looking down the world z axis at the arms' workspace (world x to the
    right, y up). Meshcat keeps the view's left edge and height and fills the window's width from there,
    so the arms are centred in a VIEW_ASPECT window."""
    center, half_x, half_y = top_down_view(geometry)
    camera = RigidTransform(RotationMatrix.MakeXRotation(-np.pi / 2), [center[0], center[1], 1.0])
    meshcat.Set2dRenderMode(camera, -half_x, half_x, -half_y, half_y)  # extents about the camera


def add_meshcat_visualizer(builder: DiagramBuilder, query_object_port, meshcat: Meshcat, publish_period=None):
    """Adds a MeshcatVisualizer (named ``meshcat_visualizer``, illustration geometry) reading
    ``query_object_port`` (e.g. the station's ``query_object``) to ``builder``; returns it.
    ``publish_period`` [s]: None = Meshcat's default."""
    params = MeshcatVisualizerParams()
    params.role = Role.kIllustration
    if publish_period is not None:
        params.publish_period = float(publish_period)
    vis = MeshcatVisualizer.AddToBuilder(builder, query_object_port, meshcat, params)
    vis.set_name(VISUALIZER_NAME)
    return vis
