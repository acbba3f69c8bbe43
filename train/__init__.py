"""Training of irujax's segmentation networks: ``python -m train.segnet``."""
