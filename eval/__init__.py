"""Evaluation of irujax maps: metrics, the paper's tables, benchmarks and profiling.

Import submodules explicitly (``from eval import metrics``); never ``import eval`` bare, which
would shadow the builtin in the importing module.
"""
