"""Contact-mode detection with hysteresis (DESIGN §4)."""

from __future__ import annotations

import numpy as np


class ContactMonitor:
    """Switches between ``"free"`` and ``"contact"`` on the measured normal force f_n (N).

    Enters contact on the first tick where f_n > ``threshold``; leaves when f_n < threshold / 2.
    """

    def __init__(self, threshold: float = 1.0) -> None:
        threshold = float(threshold)
        if not np.isfinite(threshold) or threshold <= 0.0:
            raise ValueError(
                f"contact_threshold must be a positive finite force (N), got {threshold}"
            )
        self.threshold = threshold
        self.in_contact = False
        self.switches = 0

    def update(self, f_n: float) -> bool:
        """Feed this tick's f_n; returns whether the controller is in contact mode."""
        if self.in_contact:
            if f_n < 0.5 * self.threshold:
                self.in_contact = False
                self.switches += 1
        elif f_n > self.threshold:
            self.in_contact = True
            self.switches += 1
        return self.in_contact

    def reset(self) -> None:
        """Back to free mode."""
        self.in_contact = False
        self.switches = 0
