"""h2a: dataset, transforms, baseline and scoring for H-IIA upper-stage pose estimation.

This package never imports bpy; the renderer lives in ``generator``.
"""
__version__ = "0.1.0"
