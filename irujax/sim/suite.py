"""Named benchmark intersections and the training seed space (disjoint by construction).

The benchmark is 7 intersections like the paper's RS-seq (4-way crosses, T junctions, skewed
roads, 1-4 lanes per approach), each a fixed seed plus fixed layout parameters. Training data
uses ``training_seed(i) = TRAINING_SEED_BASE + i``; every benchmark seed is below
``TRAINING_SEED_BASE``, so no training scene can be a benchmark scene.

>>> len(BENCHMARK), sorted(BENCHMARK)[0]
(7, 'cross-2lane-quiet')
>>> training_seed(0) > max(b.seed for b in BENCHMARK.values())
True
"""

import dataclasses

from irujax.sim.layout import LayoutParams
from irujax.sim.scene import SceneParams

TRAINING_SEED_BASE = 1_000_000_000
"""Training seeds start here; benchmark seeds are all smaller."""


@dataclasses.dataclass(frozen=True)
class BenchmarkScene:
    name: str
    seed: int
    params: SceneParams
    description: str
    intersection: str


def _b(name, seed, kind, angle, lanes, busy, desc, loc):
    return BenchmarkScene(name, seed, SceneParams(layout=LayoutParams(kind=kind, crossing_angle_deg=angle,
                                                                     through_lanes=lanes), busy=busy),
                          desc, loc)


BENCHMARK: dict[str, BenchmarkScene] = {
    b.name: b
    for b in (
        _b("cross-wide-4lane", 20250501, "cross", 90.0, 4, 0.6, "4-way cross, 4 through lanes, busy", "simbench01"),
        _b("cross-skew70-3lane", 20250502, "cross", 70.0, 3, 0.5, "4-way cross skewed 70°, 3 lanes", "simbench02"),
        _b("cross-2lane-quiet", 20250503, "cross", 90.0, 2, 0.2, "4-way cross, 2 lanes, light traffic", "simbench03"),
        _b("t-junction-3lane", 20250504, "T", 90.0, 3, 0.8, "T junction, 3 lanes, busy", "simbench04"),
        _b("t-skew60-2lane", 20250505, "T", 60.0, 2, 0.5, "T junction skewed 60°, 2 lanes", "simbench05"),
        _b("cross-skew80-1lane", 20250506, "cross", 80.0, 1, 0.5, "4-way cross skewed 80°, 1 lane", "simbench06"),
        _b("t-junction-4lane", 20250507, "T", 85.0, 4, 1.0, "T junction, 4 lanes, heavy traffic", "simbench07"),
    )
}
"""The benchmark suite: name -> fixed seed and parameters."""


def training_seed(i: int) -> int:
    """The ``i``-th training scene seed (``i >= 0``); never a benchmark seed.

    Raises:
      ValueError: ``i`` negative.
    """
    if i < 0:
        raise ValueError(f"training_seed index must be >= 0, got {i}")
    return TRAINING_SEED_BASE + int(i)


def is_benchmark_seed(seed: int) -> bool:
    return any(b.seed == seed for b in BENCHMARK.values())


def _check_disjoint() -> None:
    seeds = [b.seed for b in BENCHMARK.values()]
    if len(set(seeds)) != len(seeds) or max(seeds) >= TRAINING_SEED_BASE:
        raise RuntimeError("benchmark seeds must be distinct and below TRAINING_SEED_BASE")


_check_disjoint()
