"""``irujax.sim.edits``: simulated changes say exactly what they changed.

Each change of one small scene is checked against the ground-truth maps before and after:
the changed marking is where the truth says, of the class it says, and every other element
of both maps is the same (same class, same points).
"""

import numpy as np
import pytest

from irujax.sim import edits
from irujax.sim.scene import make_scene
from irujax.types import CLASS_NAMES


@pytest.fixture(scope="module")
def before():
    return make_scene(7, frames=2, image_size=(64, 36))


def _key(e):
    return (int(e.cls), tuple(np.round(e.xy, 3).ravel()))


@pytest.mark.parametrize("kind", edits.CHANGES)
def test_change_is_what_the_truth_says(before, kind):
    old = {_key(e) for e in before.gt_map.elements}
    n_decals = len(before.layout.decals)
    after, truth = edits.change_scene(before, kind, np.random.default_rng(3), frames=3)
    assert truth.map_change == edits.MAP_CHANGE[kind] and after.num_frames == 3
    new = {_key(e) for e in after.gt_map.elements}
    gone, came = old - new, new - old

    # the truth's points are the changed ground-truth elements' (densified to 2 m in the map)
    def holds(keys, side):
        if side is None:
            return not keys
        cls = CLASS_NAMES.index(side["class"])
        pts = np.asarray(side["points"])
        return len(keys) == 1 and all(k[0] == int(cls) for k in keys) and all(
            np.abs(np.asarray(k[1]).reshape(-1, 2).mean(0) - pts.mean(0)).max() < 0.5
            for k in keys)

    if kind == "move-stop-line":
        assert holds(gone, truth.before) and holds(came, truth.after)
        shift = np.asarray(truth.after["points"]) - np.asarray(truth.before["points"])
        np.testing.assert_allclose(np.linalg.norm(shift, axis=1), edits.MOVE_STOP_LINE_M)
    else:
        assert holds(gone, truth.before) and holds(came, truth.after)
    assert len(after.layout.decals) - n_decals == {
        "repaint": 0, "remove-crossing": -1, "move-stop-line": 0, "add-lane": 1}[kind]
    # the before scene is left as it was
    assert len(before.layout.decals) == n_decals
    assert {_key(e) for e in before.gt_map.elements} == old


def test_unknown_change_and_bad_weather(before):
    with pytest.raises(ValueError, match="unknown change"):
        edits.change_scene(before, "paint-it-pink", np.random.default_rng(0))
    wet = edits.bad_weather(before, np.random.default_rng(0))
    assert wet.lighting.weather == "overcast" and 0.5 <= wet.lidar.wetness <= 0.9
    assert wet.layout is before.layout and before.lidar.wetness == 0.0
