"""Tests of irujax.export."""
