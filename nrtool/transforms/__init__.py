"""Event operations shared by the stages (event images, erosion, resize, rate map)."""

from nrtool.transforms.event_image import (
    POLARITY_RULES,
    RESIZE_MODES,
    binary_erosion,
    event_images_from_events,
    events_to_image,
    rate_map,
    resize_event_image,
)

__all__ = [
    "POLARITY_RULES",
    "RESIZE_MODES",
    "binary_erosion",
    "event_images_from_events",
    "events_to_image",
    "rate_map",
    "resize_event_image",
]
