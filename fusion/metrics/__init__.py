"""Quality metrics: kNN distances, eigenvalue features, cloud-to-cloud scores, sizes, errors."""

from __future__ import annotations

from fusion.metrics.c2c import C2CResult, cloud_to_cloud, nearest_distances, precision_recall_f
from fusion.metrics.covariance import FeatureStats, eigen_features, feature_stats
from fusion.metrics.knn import KnnStats, knn_distances, knn_stats
from fusion.metrics.registration_error import TransformError, transform_error
from fusion.metrics.sizes import OrientedBox, oriented_box, size_errors

__all__ = [
    "C2CResult",
    "FeatureStats",
    "KnnStats",
    "OrientedBox",
    "TransformError",
    "cloud_to_cloud",
    "eigen_features",
    "feature_stats",
    "knn_distances",
    "knn_stats",
    "nearest_distances",
    "oriented_box",
    "precision_recall_f",
    "size_errors",
    "transform_error",
]
