"""The meshcat scene: objects present, and the animated box equal to the constraint functions."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from conftest import load
from meshcat.path import Path as MeshcatPath

from udetask.spec import resolve
from udetask.viz.scene import FLAT, ROOT, build_scene


class RecordingVisualizer:
    """Duck-typed meshcat.Visualizer that records commands instead of sending them."""

    def __init__(self, path=None, store=None):
        self.path = path or MeshcatPath(("meshcat",))
        self.store = store if store is not None else {"objects": {}, "transforms": {},
                                                      "properties": {}, "animation": None}

    def __getitem__(self, name):
        return RecordingVisualizer(self.path.append(name), self.store)

    def key(self):
        return self.path.lower()

    def set_object(self, obj, material=None):
        self.store["objects"][self.key()] = (obj, material)

    def set_transform(self, matrix=np.eye(4)):
        self.store["transforms"][self.key()] = np.asarray(matrix)

    def set_property(self, key, value):
        self.store["properties"][(self.key(), key)] = value

    def delete(self):
        prefix = self.key()
        for part in ("objects", "transforms"):
            for k in [k for k in self.store[part] if k.startswith(prefix)]:
                del self.store[part][k]

    def set_animation(self, animation, play=True, repetitions=1):
        self.store["animation"] = animation


@pytest.fixture(scope="module")
def scene():
    sc = resolve(load("twolink.yaml", "simulation.duration=2"), load_visuals=True)
    res = sc.run()
    vis = RecordingVisualizer()
    info = build_scene(vis, sc.robot, res)
    return sc, res, vis.store, info


def test_scene_has_robot_path_trail_box_and_markers(scene):
    _, _, store, info = scene
    objects = store["objects"]
    base = f"/meshcat/{ROOT}"
    assert any(k.startswith(f"{base}/robot/") for k in objects), list(objects)[:5]
    for name in ("desired", "end_effector", "box/fill", "box/edges", "markers/min_margin",
                 "trail/seg_000"):
        assert f"{base}/{name}" in objects, name
    assert info["segments"] > 10 and info["frames"] == 61     # 2 s at 30 frames per second
    assert store["animation"] is not None


def test_animated_box_equals_the_constraint_functions(scene):
    _, _, store, info = scene
    anim = store["animation"]
    clips = {p.lower(): c for p, c in anim.clips.items()}
    clip = clips[f"/meshcat/{ROOT}/box"]
    scale = np.array(clip.tracks["scale"].values)
    position = np.array(clip.tracks["position"].values)
    frames = np.array(clip.tracks["scale"].frames)
    times = frames / info["fps"]
    rng = np.random.default_rng(0)
    for k in rng.choice(len(times), 8, replace=False):
        # the log is at 0.01 s; frames take the next sample: compare at that sample's time,
        # evaluating the config's expressions F_i1, F_i2 independently
        ts = np.ceil(times[k] / 0.01 - 1e-9) * 0.01
        F11, F12 = 0.21 - 0.03 * np.sin(np.pi * ts), 0.21 + 0.03 * np.cos(np.pi * ts)
        F21 = 0.21 - 0.03 * np.cos(np.pi * ts + np.pi / 2)
        F22 = 0.21 + 0.03 * np.cos(np.pi * ts + np.pi / 2)
        np.testing.assert_allclose(scale[k], [F11 + F12, FLAT, F21 + F22], atol=1e-9)
        np.testing.assert_allclose(position[k][[0, 2]], [(F12 - F11) / 2, (F22 - F21) / 2],
                                   atol=1e-9)


def test_min_margin_marker_sits_where_the_margin_is_smallest(scene):
    _, res, store, info = scene
    s = res.series
    margin = np.minimum(s["y"] - s["bound_lower"], s["bound_upper"] - s["y"]).min(axis=1)
    k = int(np.argmin(margin))
    T = store["transforms"][f"/meshcat/{ROOT}/markers/min_margin"]
    np.testing.assert_allclose(T[[0, 2], 3], s["y"][k], atol=1e-12)
    assert info["min_margin"] == pytest.approx(margin[k])


def test_trail_segments_appear_when_the_arm_reaches_them(scene):
    _, res, store, info = scene
    clips = {p.lower(): c for p, c in store["animation"].clips.items()}
    appears = []
    for j in range(info["segments"]):
        track = clips[f"/meshcat/{ROOT}/trail/seg_{j:03d}"].tracks["visible"]
        frames, values = list(track.frames), list(track.values)
        assert frames[0] == 0 and values[-1] is True
        assert values == ([True] if j == 0 else [False, True])
        appears.append(frames[-1])
    assert appears[0] == 0
    assert all(b >= a for a, b in itertools.pairwise(appears))      # in time order
    last = appears[-1] / info["fps"]
    assert 0.9 * res.time[-1] <= last <= res.time[-1] + 1.0 / info["fps"]
