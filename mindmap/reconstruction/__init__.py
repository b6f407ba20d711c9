"""Featurized TSDF reconstruction (the policy's spatial memory) and vertex sampling."""
from .sampling import sample_vertices
from .tsdf import FeatureTSDF

__all__ = ["FeatureTSDF", "sample_vertices"]
