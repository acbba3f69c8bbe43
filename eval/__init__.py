"""Scripts that use irujax: the paper's tables (``eval.benchmark``), kernel benchmarks
(``eval.bench``), roofline floors and memory (``eval.floors``, ``eval.memory``), segmentation
scores (``eval.segnet``) and change detection (``eval.changes``). What they measure with is
the library's: the metrics (``irujax.metrics``) and the plain float64 NumPy version of the
paper's geometric path (``irujax.reference_pipeline``, which ``irujax profile`` also runs).

Import submodules explicitly (``from eval import benchmark``); never ``import eval`` bare,
which would shadow the builtin in the importing module.
"""
