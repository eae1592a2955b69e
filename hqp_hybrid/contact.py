"""Contact-mode detection with hysteresis on the measured normal force."""

from __future__ import annotations

from hqp_hybrid.options import ContactOptions


class ContactMonitor:
    """Switches between free and contact mode on the measured normal force f_n (N).

    Enters contact on the first tick where f_n > ``threshold``; leaves when
    f_n < ``release_ratio`` · threshold (see :class:`~hqp_hybrid.ContactOptions`).
    """

    def __init__(self, options: ContactOptions | None = None) -> None:
        options = ContactOptions() if options is None else options
        self.base_threshold = options.threshold
        self.release_ratio = options.release_ratio
        self.threshold = options.threshold
        self.release = options.release_ratio * options.threshold
        self.rest_height = options.rest_height
        self.in_contact = False
        self.held = False  # contact mode kept below the release level (see hold)

    def raise_threshold(self, threshold: float) -> None:
        """Use ``threshold`` (N) instead of the configured one, keeping the release ratio (a
        noisy sensor's threshold)."""
        self.threshold = threshold
        self.release = self.release_ratio * threshold

    def update(self, f_n: float) -> bool:
        """Feed this tick's f_n; returns whether the controller is in contact mode."""
        if not self.in_contact or f_n > self.threshold:  # a release went through, or contact
            self.held = False
        if self.in_contact:
            if f_n < self.release:
                self.in_contact = False
        elif f_n > self.threshold:
            self.in_contact = True
        return self.in_contact

    def hold(self) -> None:
        """Stay in contact mode this tick although f_n fell below the release level (the
        controller's call when free mode could not hold the tool off the surface). :attr:`held`
        stays set until a release goes through or f_n exceeds the threshold again."""
        self.in_contact = self.held = True

    def reset(self) -> None:
        """Back to free mode."""
        self.in_contact = self.held = False
