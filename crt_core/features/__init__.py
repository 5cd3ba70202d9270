"""Backbones, region features and the cached feature store (docs/design.md §2 and §5).

- :mod:`.efficientnet`: EfficientNet-Lite0 (the default backbone; packaged ImageNet weights, 1280-d)
- :mod:`.resnet`: ResNet-50 (the paper's; torchvision-compatible keys, 2048-d)
- :mod:`.backbones`: registry, weight loading with provenance, batched eval extraction
- :mod:`.detector`: the simulated detector of the default context regions (jitter, misses, reading order)
- :mod:`.regions`: crops, context order, assembly into a FeatureBatch, features for a user image
- :mod:`.cache`: the per-split FeatureStore and its on-disk cache
"""
from crt_core.features.backbones import (BACKBONES, RANDOM_WEIGHTS, Backbone, BackboneSpec, BackboneWeightsError,
                                         describe_weights, extract_grid, extract_pooled, get_spec, load_backbone,
                                         resnet50_weights_path)
from crt_core.features.cache import (FeatureStore, ImageFeatures, build_feature_store, cache_key, cache_key_fields,
                                     cache_path, image_path_of, load_or_build_features)
from crt_core.features.cache_file import FeatureCacheError, read_payload, save_store
from crt_core.features.detector import CONTEXT_MODES, Detections, reading_order, simulate_detections
from crt_core.features.efficientnet import EfficientNetLite0
from crt_core.features.regions import (assemble_regions, context_order, crop_region, features_for_query,
                                       image_to_tensor, load_image, margin_box, normalised_box, query_context,
                                       resize_whole, scene_context_boxes, stack_batch)
from crt_core.features.resnet import ResNet50

__all__ = [
    "BACKBONES", "RANDOM_WEIGHTS", "Backbone", "BackboneSpec", "BackboneWeightsError", "describe_weights",
    "extract_grid", "extract_pooled", "get_spec", "load_backbone", "resnet50_weights_path",
    "FeatureCacheError", "FeatureStore", "ImageFeatures", "build_feature_store",
    "cache_key", "cache_key_fields", "cache_path", "image_path_of", "load_or_build_features",
    "read_payload", "save_store", "EfficientNetLite0", "assemble_regions",
    "context_order", "crop_region", "features_for_query", "image_to_tensor", "load_image", "margin_box",
    "normalised_box", "resize_whole", "stack_batch", "ResNet50", "CONTEXT_MODES", "Detections",
    "reading_order", "simulate_detections", "query_context", "scene_context_boxes",
]
