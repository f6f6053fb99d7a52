"""ebca: event-based collision avoidance over unreliable networks."""

__version__ = "0.1.0"
