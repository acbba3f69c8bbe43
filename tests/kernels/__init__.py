"""Tests of the Warp kernels and their JAX bridges."""
