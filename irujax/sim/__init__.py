"""Synthetic roadside intersections: camera + LiDAR sequences with ground-truth vector maps.

- ``make_scene(seed, ...)`` / ``scene_by_name(name, ...)``: a complete scene (layout, sensors,
  lighting, traffic); ``scene.gt_map`` is the ground truth in the sensor frame.
- ``render_frame(scene, i)``: camera image, label image, LiDAR cloud of frame ``i``.
- ``simulate_sequence(out_dir, scene, frames=...)``: the SPD infrastructure-side layout.
- ``suite.BENCHMARK`` / ``suite.training_seed``; ``training.camera_samples`` /
  ``training.bev_samples``.
- ``SceneParams(randomize=True)``: the wide domain-randomization distribution of the training
  data (ranges in ``domain.WIDE`` and ``docs/simulator.md``); the default distribution, which
  the benchmark scenes use, is unchanged by it.

Module docstrings hold the physics: ``domain`` (the randomized ranges), ``layout`` (geometry,
markings, GT), ``surface`` (paint, wear, box-filtered sampling), ``raycast`` (the hit routine),
``lidar`` (beam table, returns), ``camera`` (image formation), ``traffic``, ``scene``,
``render``, ``sequence`` (on-disk layout).
"""

from irujax.sim.scene import Scene, SceneParams, make_scene

__all__ = ["Scene", "SceneParams", "make_scene", "render_frame", "scene_by_name", "simulate_sequence"]


def render_frame(scene, index, **kwargs):
    """Camera image, label image and LiDAR cloud of frame ``index`` (see ``irujax.sim.render``)."""
    from irujax.sim.render import render_frame as _render

    return _render(scene, index, **kwargs)


def scene_by_name(name: str, *, params: SceneParams | None = None, name_as: str | None = None,
                  intersection: str | None = None, **kwargs) -> Scene:
    """A benchmark scene by name (``irujax.sim.suite.BENCHMARK``: its seed, parameters,
    display name and ``intersection_loc``; ``params`` / ``name_as`` / ``intersection``
    replace them); ``kwargs`` go to ``make_scene`` (frames, image_size)."""
    from irujax.sim.suite import BENCHMARK

    if name not in BENCHMARK:
        raise KeyError(f"unknown scene {name!r}; known: {', '.join(sorted(BENCHMARK))}")
    b = BENCHMARK[name]
    return make_scene(b.seed, params=params or b.params, name=name_as or b.name,
                      intersection=intersection or b.intersection, **kwargs)


def simulate_sequence(out_dir, scene, **kwargs):
    """Writes ``scene`` as an SPD infrastructure-side dataset (see ``irujax.sim.sequence``)."""
    from irujax.sim.sequence import simulate_sequence as _simulate

    return _simulate(out_dir, scene, **kwargs)
