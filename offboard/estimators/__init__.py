"""Estimators of what the simplified model misses: momentum observer and adaptive law."""

from offboard.estimators.adaptive_law import AdaptiveGains, AdaptiveLaw, AdaptiveOutput
from offboard.estimators.momentum_observer import MomentumObserver

__all__ = ["AdaptiveGains", "AdaptiveLaw", "AdaptiveOutput", "MomentumObserver"]
