"""pickpoint: RGB-D perception for fruit-harvesting robots."""

__version__ = "0.1.0"

import pickpoint.models  # noqa: E402,F401  (cheap, no torch: activates the Ultralytics plug-in hook)
