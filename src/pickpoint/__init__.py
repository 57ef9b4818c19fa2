"""pickpoint: RGB-D perception for fruit-harvesting robots."""

__version__ = "0.1.0"
