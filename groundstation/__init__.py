"""The ground station application: link, motion capture, estimator, controller, safety, missions."""

__version__ = "0.1.0"
