"""Slow, obviously correct float64 NumPy/SciPy references that tests compare stages against.

One module per domain (``dense``: gridding, projection, RANSAC scoring, plane fits, SOR,
clustering); other engineers add their own modules here.
"""
