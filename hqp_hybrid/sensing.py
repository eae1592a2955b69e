"""Wrench conditioning: what the controller believes of the force/torque reading F_c.

Each tick :meth:`WrenchConditioner.update` turns the raw reading (world frame, force then torque
on the tool) into an estimate, in this order:

1. **continuity** (:class:`Continuity`, run by the controller): a tick whose q does not follow
   from the last one's (q, q̇) within ``SensingOptions.continuity`` restarts the conditioner
   (filter, outlier count, hold); the reading then passes as it is (minus the bias);
2. **non-finite or stale** (in contact, ``stale_ticks`` identical readings): the last estimate is
   held for up to ``hold_time``; beyond it the reading is *lost* (the controller sends its safe
   command);
3. **outlier**: a force farther than ``outlier_force`` from the estimate is not believed for up
   to ``outlier_ticks`` ticks (the estimate is held); the next one is believed and the filter
   restarts on it (a real step). In free mode within ``free_distance`` of the modelled surface,
   where a touchdown is possible, such a jump is the impact and is believed at once;
4. **bias**: in free mode, while the surface model says contact is impossible (φ(x) >
   ``free_distance``), the low-passed reading is learned as the sensor's offset, with time
   constant ``bias_time``, and its spread as the noise level
   (:attr:`WrenchConditioner.noise_std`, which raises the contact threshold to ``noise_margin``
   σ); :meth:`WrenchConditioner.tare` sets the offset at once;
5. **low-pass**: a Butterworth filter of ``order`` (``scipy.signal.butter``) at ``cutoff_hz``,
   its low-frequency delay :attr:`WrenchConditioner.delay`.

The flags of a tick name what was done (``"wrench_held"``, ``"wrench_stale"``,
``"wrench_outlier"``, ``"wrench_lost"``); the estimate is trusted only on a tick without them.
A reading of exactly 0 (a simulator's, without contact) is never stale: a dead sensor that
sends zeros is not detected.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal

from hqp_hybrid import _kernels
from hqp_hybrid.options import SensingOptions


@dataclass(frozen=True)
class Conditioned:
    """One tick's conditioned wrench.

    Attributes:
        wrench: The estimate of F_c (N, N·m; world frame, shape (6,)), or None when the reading
            is lost (held beyond ``hold_time``).
        flags: What was done to the reading this tick (empty: filtered only).
        fault: ``"nonfinite_wrench"`` or ``"stale_wrench"`` when the reading is lost or held
            for that reason, else None.
    """

    wrench: np.ndarray | None
    flags: tuple[str, ...] = ()
    fault: str | None = None

    @property
    def trusted(self) -> bool:
        """The estimate comes from this tick's reading."""
        return self.wrench is not None and not self.flags


class LowPass:
    """A Butterworth low-pass run one sample at a time on ``channels`` channels (direct form II
    transposed per second-order section, coefficients from ``scipy.signal.butter``; each sample
    is one compiled call, ``hqp_hybrid._kernels.sos_step``).

    Args:
        cutoff_hz: Cut-off (Hz), below half the sample rate.
        order: Filter order.
        dt: Sample period (s).
        channels: Width of each sample; 0 for plain float samples.
    """

    def __init__(self, cutoff_hz: float, order: int, dt: float, channels: int = 6) -> None:
        fs = 1.0 / dt
        if not cutoff_hz < fs / 2:
            raise ValueError(f"sensing.cutoff_hz must be below half the tick rate ({fs / 2} Hz)")
        self.sos = np.ascontiguousarray(signal.butter(order, cutoff_hz, fs=fs, output="sos"))
        b, a = signal.butter(order, cutoff_hz, fs=fs)
        _, gd = signal.group_delay((b, a), w=[1e-9 * fs], fs=fs)
        self.delay = float(gd[0]) * dt  # samples → s
        self._scalar = channels == 0
        #: The sections' delay lines z₀, z₁: shape (sections, 2, channels).
        self.z = np.zeros((self.sos.shape[0], 2, max(channels, 1)))

    def reset(self, x: np.ndarray | float) -> None:
        """Steady state at x (the output equals x from now on if x stays)."""
        _kernels.sos_reset(self.sos, self.z, float(x) if self._scalar else x)

    def __call__(self, x: np.ndarray | float) -> np.ndarray | float:
        """The filtered sample (x is not modified): an array of the channels, or a float for
        plain float samples."""
        return _kernels.sos_step(self.sos, self.z, float(x) if self._scalar else x)


class WrenchConditioner:
    """Filters, checks and de-biases the measured wrench (see the module docstring).

    Args:
        options: The settings.
        dt: The control period (s).
    """

    def __init__(self, options: SensingOptions, dt: float) -> None:
        self.options = options
        self.dt = dt
        self._lowpass = (
            None if options.cutoff_hz is None else LowPass(options.cutoff_hz, options.order, dt)
        )
        self._hold_ticks = int(np.floor(options.hold_time / dt + 1e-9))
        self._bias_alpha = 0.0 if options.bias_time is None else dt / (options.bias_time + dt)
        self.bias = np.zeros(6)
        self._variance = 0.0
        self.reset()

    @property
    def noise_std(self) -> float:
        """Standard deviation of the filtered force reading (N, per axis), learned with the bias
        while contact is impossible; 0 before any such tick."""
        return math.sqrt(self._variance)

    def contact_threshold(self, threshold: float) -> float:
        """The contact threshold to use (N): ``threshold``, raised to ``noise_margin`` times
        :attr:`WrenchConditioner.noise_std` so that noise alone does not make a touchdown."""
        return max(threshold, self.options.noise_margin * self.noise_std)

    @property
    def delay(self) -> float:
        """Delay of the low-pass at low frequency (s); 0 without one."""
        return 0.0 if self._lowpass is None else self._lowpass.delay

    def reset(self) -> None:
        """Forget the filter, the hold and the outlier count (not the bias)."""
        self._estimate: np.ndarray | None = None  # the filtered, de-biased wrench
        self._smoothed: np.ndarray | None = None  # the filtered raw reading (bias included)
        self._held = 0
        self._held_fault: str | None = None
        self._rejected = 0
        self._last_raw: list[float] | None = None
        self._repeats = 0

    def tare(self) -> None:
        """Take the current filtered reading as the sensor's zero (call it with the tool free)."""
        if self._smoothed is not None:
            self.bias = self._smoothed.copy()
            self._estimate = np.zeros(6)

    def update(self, wrench: np.ndarray, in_contact: bool, distance: float) -> Conditioned:
        """Condition this tick's reading (call :meth:`reset` first when the stream restarts,
        see :class:`Continuity`).

        Args:
            wrench: The raw F_c (shape (6,); force then torque, world frame); may be non-finite.
            in_contact: The controller's mode on the previous tick (the stale test runs in
                contact only, the bias learning in free mode only).
            distance: φ(x) of the tool centre to the modelled surface (m); bias learning runs
                above ``free_distance``.
        """
        opts = self.options
        raw = wrench.tolist()  # six plain floats: the checks below are cheaper on them
        finite = all(map(math.isfinite, raw))
        stale = False
        if finite and in_contact and self._last_raw is not None:
            same = raw == self._last_raw and any(raw)
            self._repeats = self._repeats + 1 if same else 0
            stale = self._repeats + 1 >= opts.stale_ticks
        elif finite:
            self._repeats = 0
        if finite:
            self._last_raw = raw
        if not finite or stale:
            fault = "nonfinite_wrench" if not finite else "stale_wrench"
            return self._hold(fault, "wrench_stale" if stale else None)
        if self._estimate is None:  # first tick of a stream: no history to test against
            return self._restart(wrench)
        jump = math.dist(raw[:3], self._smoothed[:3].tolist())
        # in free mode where the surface model allows contact, a jump is the touchdown's impact:
        # believed at once (held as an outlier, the controller would go on pushing for
        # outlier_ticks ticks into a surface it does not see)
        impact = not in_contact and distance <= opts.free_distance
        if jump > opts.outlier_force and not impact and self._rejected < opts.outlier_ticks:
            self._rejected += 1
            held = self._hold(None, "wrench_outlier")
            return held
        if jump > opts.outlier_force:  # believed after outlier_ticks: a real step
            return self._restart(wrench)
        self._rejected = 0
        self._held = 0
        self._held_fault = None
        smoothed = wrench.copy() if self._lowpass is None else self._lowpass(wrench)
        self._smoothed = smoothed
        if not in_contact and distance > opts.free_distance and self._bias_alpha > 0.0:
            self.bias += self._bias_alpha * (smoothed - self.bias)
            deviation = smoothed[:3] - self.bias[:3]
            self._variance += self._bias_alpha * (float(deviation @ deviation) / 3 - self._variance)
        self._estimate = smoothed - self.bias  # a new array each tick: handed out as it is
        return Conditioned(self._estimate)

    def _restart(self, wrench: np.ndarray) -> Conditioned:
        self._rejected = 0
        self._held = 0
        self._held_fault = None
        if self._lowpass is not None:
            self._lowpass.reset(wrench)
        self._smoothed = wrench.copy()
        self._estimate = wrench - self.bias
        return Conditioned(self._estimate)

    def _hold(self, fault: str | None, flag: str | None) -> Conditioned:
        """Keep the last estimate for up to hold_time; then the reading is lost."""
        flags = ("wrench_held",) if flag is None else (flag, "wrench_held")
        fault = fault or self._held_fault
        self._held_fault = fault
        self._held += 1
        if self._estimate is None or self._held > self._hold_ticks:
            self._estimate = None  # the next good reading starts afresh (the filter is stale)
            return Conditioned(None, (*flags, "wrench_lost"), fault or "nonfinite_wrench")
        return Conditioned(self._estimate, flags, fault)


class Continuity:
    """Whether consecutive ticks belong to one motion: ‖q − (q_prev + q̇_prev dt)‖∞ ≤ tolerance.

    Args:
        tolerance: The bound (rad).
        dt: The control period (s).
    """

    def __init__(self, tolerance: float, dt: float) -> None:
        self.tolerance = tolerance
        self.dt = dt
        self._predicted: np.ndarray | None = None  # q_prev + q̇_prev dt, a buffer of its own
        self._has = False  # whether _predicted holds the last call's prediction

    def check(self, q: np.ndarray, v: np.ndarray) -> bool:
        """Whether (q, v) follows the last call's; records them for the next call (one compiled
        call, ``cpp/kernels.cpp``)."""
        if self._predicted is None or self._predicted.shape != q.shape:
            self._predicted, self._has = np.empty(q.shape), False
        ok = _kernels.continuity(q, v, self._predicted, self._has, self.dt, self.tolerance)
        self._has = True
        return ok

    def reset(self) -> None:
        """The next tick starts a new motion."""
        self._has = False
