"""What the UAV sees: camera sources, AprilTag-bundle detection and the bundle's pose (PnP).

The measurement types shared with the estimator and the pipeline are in ``types``.
"""
