"""HD-map metrics: semantic IoU, Chamfer distance, instance AP, MapTR AP, distance bands.

The library's evaluation, used by ``irujax map`` (``evaluation.json``), ``irujax eval``,
``irujax diff`` and the scripts under ``eval/``; one module per part:

- ``rasterize``: clipping to the evaluation patch and HDMapNet-style rasters;
- ``distance``: nearest-pixel Chamfer distances and mask IoU;
- ``ap``: precision-recall curves and 10-point AP;
- ``maptr``: MapTR's Chamfer AP on resampled vectors;
- ``bands``: IoU and point density per distance band from the sensor;
- ``evaluation``: ``evaluate``, which composes them over a dataset of maps.

One call does everything::

    from irujax.metrics import MetricParams, evaluate
    result = evaluate([pred_map], [gt_map], params=MetricParams())
    result["mean"]["mIoU"], result["per_class"]["stop_line"]["AP"]

The rules, step by step, are in ``irujax.metrics.evaluation``'s docstring.
"""

from irujax.metrics.evaluation import MetricParams, evaluate, pairwise_instances

__all__ = ["MetricParams", "evaluate", "pairwise_instances"]
