"""The meshcat scene of a run: the arm (its URDF visual meshes), the desired path, the
end-effector trail, the time-varying constraint box, and markers at the smallest margin and at
violations, animated together at real-time speed with meshcat's animation controls.

Scene tree (names are stable, tests read them)::

    /udetask/robot/...              visual meshes (Pinocchio's MeshcatVisualizer)
    /udetask/desired                desired path y_d(t) (green line)
    /udetask/trail/seg_NNN          actual path, one segment per slice of time, each becoming
                                    visible when the arm gets there (blue)
    /udetask/end_effector           sphere on the end-effector (animated)
    /udetask/box                    unit box scaled and moved to [-F_i1, F_i2] per frame
    /udetask/box/fill, /box/edges   translucent faces and wireframe
    /udetask/markers/min_margin     red sphere where the margin to a bound was smallest
    /udetask/markers/violation_NNN  orange spheres at samples outside the box

For a planar task the box is a rectangle in the arm's plane (thin along the free axis).
"""

from __future__ import annotations

import contextlib
import sys
import warnings
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from udetask.results import SimResult
from udetask.robot import AXES, Robot

ROOT = "udetask"
FPS = 30
TRAIL_SEGMENTS = 120
FLAT = 0.004  # thickness of the box along an axis that is not a task axis, m


@dataclass
class SceneFrames:
    """Everything animated, sampled at the animation's frame times (world frame)."""

    times: np.ndarray          # (F,)
    configurations: np.ndarray  # (F, nq)
    ee: np.ndarray             # (F, 3) end-effector position
    box_center: np.ndarray     # (F, 3)
    box_size: np.ndarray       # (F, 3)


def world_points(robot: Robot, task_values: np.ndarray, fill: np.ndarray) -> np.ndarray:
    """Task coordinates (relative to the task origin) as world points; axes that are not task
    axes take their value from ``fill`` (3,)."""
    pts = np.tile(fill, (task_values.shape[0], 1)).astype(float)
    for i, a in enumerate(robot.axis_names):
        pts[:, AXES[a]] = task_values[:, i] + robot.origin[i]
    return pts


def sample_frames(robot: Robot, result: SimResult, fps: int = FPS) -> SceneFrames:
    """Resample the logged run at the animation's frame rate (real time)."""
    t = result.time
    if t.size == 0:
        raise ValueError("the run logged no samples")
    frames = np.arange(0.0, t[-1] + 1e-9, 1.0 / fps)
    idx = np.clip(np.searchsorted(t, frames), 0, t.size - 1)
    s = result.series
    q = np.array([robot.configuration(s["q"][k]) for k in idx])
    ee = np.array([_frame_position(robot, qk) for qk in q])
    fill = ee[0]
    lower = world_points(robot, s["bound_lower"][idx], fill)
    upper = world_points(robot, s["bound_upper"][idx], fill)
    size = upper - lower
    free = [k for k in range(3) if k not in robot.axes]
    size[:, free] = FLAT
    center = 0.5 * (lower + upper)
    return SceneFrames(frames, q, ee, center, size)


def _aim_camera(vis, robot: Robot, frames: SceneFrames) -> None:
    """Look at the constraint box: square onto the plane of a planar task, obliquely for a
    3-D one, from a distance that frames both the arm and the box."""
    import meshcat.transformations as tf

    target = frames.box_center[0]
    free = [k for k in range(3) if k not in robot.axes]
    if len(free) == 1:
        direction = np.zeros(3)
        direction[free[0]] = -1.0          # e.g. from -y onto the x-z plane
        direction[2] += 0.15
    else:
        direction = np.array([1.0, -1.3, 0.7])
    direction /= np.linalg.norm(direction)
    reach = max(float(np.max(np.linalg.norm(frames.ee, axis=1))), 0.3)
    extent = float(np.max(frames.box_size))
    distance = 1.7 * max(reach, extent)
    offset = direction * distance
    vis["/Cameras/default"].set_transform(tf.translation_matrix(target))
    # meshcat's camera lives in a y-up frame: world (x, y, z) is (x, z, -y) there
    vis["/Cameras/default/rotated/<object>"].set_property(
        "position", [float(offset[0]), float(offset[2]), float(-offset[1])])


def _frame_position(robot: Robot, q: np.ndarray) -> np.ndarray:
    pin.framesForwardKinematics(robot.model, robot.data, q)
    return robot.data.oMf[robot.frame_id].translation.copy()


def build_scene(vis, robot: Robot, result: SimResult, fps: int = FPS) -> dict[str, object]:
    """Draw ``result`` of ``robot`` into meshcat visualizer ``vis`` and set the animation.

    Returns a summary (paths drawn, frame count, where the smallest margin was) for tests and
    for the CLI's message.
    """
    import meshcat.animation as mca
    import meshcat.geometry as g
    import meshcat.transformations as tf
    from pinocchio.visualize import MeshcatVisualizer

    frames = sample_frames(robot, result, fps)
    root = vis[ROOT]
    root.delete()
    s = result.series
    fill = frames.ee[0]

    # the arm
    viz = None
    if robot.visual_model is not None and len(robot.visual_model.geometryObjects) > 0:
        viz = MeshcatVisualizer(robot.model, robot.visual_model, robot.visual_model)
        with contextlib.redirect_stdout(sys.stderr), warnings.catch_warnings():
            warnings.simplefilter("ignore")      # "meshcat.Visualizer has no get_image()"
            viz.initViewer(viewer=root["robot"])
        viz.loadViewerModel(rootNodeName="arm")
        viz.display(frames.configurations[0])

    # desired path and full actual path (static), trail segments (animated visibility)
    desired = world_points(robot, s["yd"], fill)
    root["desired"].set_object(g.Line(g.PointsGeometry(desired.T.astype(np.float32)),
                                      g.LineBasicMaterial(color=0x22AA22, linewidth=2)))
    actual = world_points(robot, s["y"], fill)
    cuts = np.linspace(0, len(actual) - 1, min(TRAIL_SEGMENTS, max(len(actual) - 1, 1)) + 1)
    cuts = np.unique(cuts.astype(int))
    for j in range(len(cuts) - 1):
        seg = actual[cuts[j]: cuts[j + 1] + 1]
        root["trail"][f"seg_{j:03d}"].set_object(
            g.Line(g.PointsGeometry(seg.T.astype(np.float32)),
                   g.LineBasicMaterial(color=0x1F5FD0, linewidth=3)))
    root["end_effector"].set_object(g.Sphere(0.008), g.MeshLambertMaterial(color=0x1F5FD0))

    # the constraint box: a unit box, scaled and moved every frame
    box = root["box"]
    box["fill"].set_object(g.Box([1.0, 1.0, 1.0]),
                           g.MeshLambertMaterial(color=0xE0A000, transparent=True, opacity=0.18,
                                                 depthWrite=False))
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)])
    edges = [(a, b) for a in range(8) for b in range(a + 1, 8)
             if np.sum(np.abs(corners[a] - corners[b])) == 1.0]
    box["edges"].set_object(g.LineSegments(
        g.PointsGeometry(np.array([corners[k] for e in edges for k in e]).T.astype(np.float32)),
        g.LineBasicMaterial(color=0xB07000, linewidth=2)))

    # markers
    margin = np.minimum(s["y"] - s["bound_lower"], s["bound_upper"] - s["y"])
    k_min = int(np.argmin(np.min(margin, axis=1)))
    axis_min = int(np.argmin(margin[k_min]))
    root["markers"]["min_margin"].set_object(g.Sphere(0.012),
                                             g.MeshLambertMaterial(color=0xE02020))
    root["markers"]["min_margin"].set_transform(tf.translation_matrix(actual[k_min]))
    violating = np.flatnonzero(np.any(margin < 0, axis=1))
    for j, k in enumerate(violating[:: max(1, len(violating) // 200)][:200]):
        node = root["markers"][f"violation_{j:03d}"]
        node.set_object(g.Sphere(0.006), g.MeshLambertMaterial(color=0xFF7F00))
        node.set_transform(tf.translation_matrix(actual[k]))

    # animation: arm, end-effector, box, trail visibility, all on one clock
    anim = mca.Animation(default_framerate=fps)
    seg_start = result.time[cuts[:-1]] if len(cuts) > 1 else np.zeros(0)
    geom_data = robot.visual_model.createData() if viz is not None else None
    for i in range(len(frames.times)):
        with anim.at_frame(root, i) as frame:
            if viz is not None:
                pin.forwardKinematics(robot.model, robot.data, frames.configurations[i])
                pin.updateGeometryPlacements(robot.model, robot.data, robot.visual_model,
                                             geom_data)
                for gid, obj in enumerate(robot.visual_model.geometryObjects):
                    name = viz.getViewerNodeName(obj, pin.GeometryType.VISUAL)
                    rel = name.split(f"{ROOT}/robot/", 1)[-1]
                    frame["robot"][rel].set_transform(geom_data.oMg[gid].homogeneous)
            frame["end_effector"].set_transform(tf.translation_matrix(frames.ee[i]))
            frame["box"].set_transform(tf.translation_matrix(frames.box_center[i]))
            frame["box"].set_property("scale", "vector3", frames.box_size[i].tolist())
    # each trail segment: hidden from frame 0 until the frame its first sample is reached
    for j, t0 in enumerate(seg_start):
        first = int(np.searchsorted(frames.times, t0 - 1e-9))
        name = f"seg_{j:03d}"
        with anim.at_frame(root, 0) as frame:
            frame["trail"][name].set_property("visible", "boolean", first == 0)
        if 0 < first < len(frames.times):
            with anim.at_frame(root, first) as frame:
                frame["trail"][name].set_property("visible", "boolean", True)
    vis.set_animation(anim, play=True, repetitions=1)
    _aim_camera(vis, robot, frames)
    return {"frames": len(frames.times), "fps": fps, "segments": len(seg_start),
            "min_margin": float(margin[k_min, axis_min]), "min_margin_time":
            float(result.time[k_min]), "min_margin_axis": robot.axis_names[axis_min],
            "violations": len(violating), "frames_data": frames}
