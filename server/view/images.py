"""The image panel's drawing: the one annotator of `server.camera_image`, re-exported."""

from server.camera_image import (
    BAND_PX,
    DESIRED_RGB,
    ERROR_RGB,
    LIMIT_PX,
    TRACKED_RGB,
    ImagePoint,
    annotate,
    caption,
    desired_point_px,
    feature_axes,
    image_points,
    legend_items,
    placeholder_image,
)

__all__ = [
    "BAND_PX",
    "DESIRED_RGB",
    "ERROR_RGB",
    "LIMIT_PX",
    "TRACKED_RGB",
    "ImagePoint",
    "annotate",
    "caption",
    "desired_point_px",
    "feature_axes",
    "image_points",
    "legend_items",
    "placeholder_image",
]
