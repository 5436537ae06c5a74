"""fusionnav: imitation-learned RGB-D obstacle avoidance for differential-drive robots."""

__version__ = "0.1.0"
