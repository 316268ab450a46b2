"""One router per resource: health, presets, runs."""
