"""Mover capacity of the renderer: fractional frames hold the agents of both neighbours."""

import dataclasses

import numpy as np

from irujax.sim import traffic as traffic_mod
from irujax.sim.render import Renderer
from irujax.sim.scene import SceneParams, make_scene
from irujax.sim.suite import training_seed


def test_capacity_covers_an_agent_entering_as_another_leaves():
    """32 cars present at frame 0 only and one at frame 1 only: each integer frame needs at
    most 32 boxes, the LiDAR sweep between them 33 (``movers(0.5)``). The renderer once sized
    its buffers from integer frames and refused such a frame ("movers exceed capacity")."""
    scene = make_scene(int(training_seed(3)), frames=2, image_size=(64, 36),
                       params=SceneParams(busy=0.0))
    path = traffic_mod.Path(np.array([[20.0, -5.0], [60.0, -5.0]]), s_stop=-np.inf)
    car = traffic_mod.Material(top=(0.2, 0.2, 0.2), side=(0.3, 0.3, 0.3), rho=0.4)

    def agent(s):
        return traffic_mod.Agent("car", (4.5, 1.8, 1.5), car, None, 0, (0, 0),
                                 np.asarray(s, float))

    leaving = [agent([1.2 * k, np.nan]) for k in range(32)]
    plan = traffic_mod.TrafficPlan([path], [*leaving, agent([np.nan, 5.0])], 2, 0.1,
                                   np.ones(2, bool))
    scene = dataclasses.replace(scene, traffic=plan)
    at = [len(traffic_mod.frame_primitives(plan, f, scene.ground_z)[0]) for f in (0, 1)]
    assert at == [32, 1]
    r = Renderer(scene)
    prims, box_mat, _ = r.movers(0.5)
    assert int(np.sum(np.asarray(prims.boxes.valid))) == 33
    assert r.cap_b >= 33 and box_mat.shape[0] == r.cap_b
