"""A sensing-delay line for N vehicles: a ring buffer of past sensor samples.

The controller of every vehicle acts on what its sensor reported ``delay``
seconds ago. The line stores the last samples of each vehicle, taken once per
simulation step ``step``, and answers "what was reported at ``t_now - delay``".

Delays that are not a multiple of the step
------------------------------------------
With ``delay = (j + w)·step``, ``j`` an integer and ``0 <= w < 1``, the
delayed value of a *continuous* channel is the linear interpolation between
the samples ``j`` and ``j + 1`` steps old::

    x(t - delay) ≈ (1 - w)·x[t - j·step] + w·x[t - (j + 1)·step]

which is exact for signals linear over one step and has an error of at most
``step²/8·max|x''|`` otherwise. A *held* channel (which vehicle the sensor
saw, event counters) is not interpolated: it takes the newest sample not newer
than ``t - delay``, i.e. the sample ``ceil(delay/step)`` steps old. Where the
held ``target`` channel differs between the two samples that bracket
``t - delay`` (the sensor switched to another vehicle in between), the
continuous channels take that same older sample too, so a reading never
blends two different vehicles. When ``delay`` is a multiple of the step
(within 1e-9 steps) no interpolation happens and the delay is exact.

Midpoint reading (``midpoint=True``)
------------------------------------
A controller that holds its demand over the coming step ``[t, t + step)``
and computes it from ``x(t - delay)`` acts, on average over the step, on a
reading ``delay + step/2`` old: the zero-order hold adds half a step of
delay, an O(step) error against the continuous law ``u(t) = K·x(t - delay)``.
With ``midpoint=True`` the continuous channels are read at the middle of the
coming step instead, ``t + step/2 - delay`` (interpolated between the samples
that bracket it, as above; available because ``delay >= step``), which makes
the held demand the law's value at the step's midpoint, an O(step²) error.
The held channels (the events: a switch of the sensed vehicle, a cut-in
count) are read as without it, from the sample ``ceil(delay/step)`` steps
old, so an event that lies on a sample acts at that sample and an off-grid
one at the next sample; where the target differs between that sample and
the bracketing ones, the continuous channels take that sample too. With
``delay = 0`` there is no future sample to read and the option does nothing.

A delay in ``(0, step)`` is refused: the line would mix the current sample
with the previous one, a one-step low-pass filter rather than a delay. Use
``delay = 0`` (no buffer: the current sample is returned unchanged) or a
simulation step no longer than the delay.
"""

from __future__ import annotations

import math

import numpy as np

from acc_controller.validation import ParameterError, require_nonnegative, require_positive

__all__ = ["DelayLine", "delay_in_steps"]

#: Tolerance (in steps) within which ``delay/step`` counts as an integer.
_INTEGER_TOLERANCE = 1e-9


def delay_in_steps(delay: float, step: float) -> tuple[int, float]:
    """Split ``delay/step`` into whole steps ``j`` and a fraction ``w`` in ``[0, 1)``.

    Parameters
    ----------
    delay : float
        Sensing delay θ (s), ``>= 0``.
    step : float
        Sampling step (s), ``> 0``.

    Returns
    -------
    j : int
        Whole steps.
    w : float
        Fraction of a step; exactly 0.0 when ``delay/step`` is an integer
        within 1e-9.

    Raises
    ------
    ParameterError
        If ``0 < delay < step``.

    Examples
    --------
    >>> delay_in_steps(0.3, 0.01)
    (30, 0.0)
    >>> j, w = delay_in_steps(0.25, 0.1); (j, round(w, 12))
    (2, 0.5)
    """
    delay = require_nonnegative("delay", delay, "s")
    step = require_positive("step", step, "s")
    ratio = delay / step
    nearest = round(ratio)
    if abs(ratio - nearest) <= _INTEGER_TOLERANCE * max(1.0, ratio):
        return int(nearest), 0.0
    if ratio < 1.0:
        raise ParameterError(
            f"delay must be 0 or at least one step ({step!r} s), got {delay!r} s: "
            "a delay shorter than the step cannot be sampled"
        )
    whole = math.floor(ratio)
    return int(whole), float(ratio - whole)


class DelayLine:
    """Ring buffer of sensor samples for ``n_rows`` vehicles.

    Parameters
    ----------
    n_rows : int
        Number of vehicles.
    n_continuous : int
        Number of continuous channels (interpolated), e.g. spacing, speeds.
    n_held : int
        Number of held channels (never interpolated), e.g. the id code of the
        sensed vehicle (channel 0 when ``target_channel=0``) and event counters.
    delay : float
        Sensing delay θ (s), ``0`` or ``>= step``.
    step : float
        Sampling step (s).
    target_channel : int or None
        Index of the held channel that identifies the sensed vehicle; where it
        differs between the bracketing samples, interpolation is skipped
        (see the module notes). ``None``: always interpolate.
    midpoint : bool
        Read the continuous channels half a step later, at the midpoint of
        the step the reading will be held over (see the module notes);
        ``False`` (default): at ``t - delay``.

    Notes
    -----
    Samples are pushed once per step with :meth:`push` *before* :meth:`read`,
    so the newest sample is the current one (0 steps old). The buffer holds
    ``j + 2`` samples for a delay of ``(j + w)`` steps. Arrays are shaped
    ``(n_rows, n_channels)``; the buffer itself is
    ``(n_slots, n_rows, n_channels)`` (time first, so one push writes one
    contiguous slab).
    """

    def __init__(
        self,
        n_rows: int,
        n_continuous: int,
        n_held: int,
        delay: float,
        step: float,
        target_channel: int | None = 0,
        *,
        midpoint: bool = False,
    ) -> None:
        self.delay = require_nonnegative("delay", delay, "s")
        self.step = require_positive("step", step, "s")
        self.whole_steps, self.fraction = delay_in_steps(self.delay, self.step)
        if not (isinstance(n_rows, (int, np.integer)) and n_rows >= 0):
            raise ParameterError(f"n_rows must be an integer >= 0, got {n_rows!r}")
        if target_channel is not None and not 0 <= target_channel < n_held:
            raise ParameterError(
                f"target_channel must index a held channel (0..{n_held - 1}), got {target_channel!r}"
            )
        self.n_slots = self.whole_steps + 2
        self.target_channel = target_channel
        self.midpoint = bool(midpoint) and self.delay > 0.0
        # Ages (in steps) of the samples read: the held channels' sample, and the two continuous
        # samples that bracket the reading time with the weight of the older one.
        self._held_age = self.whole_steps + int(self.fraction > 0.0)
        if self.midpoint:
            if self.fraction >= 0.5:
                self._continuous_age, older_weight = self.whole_steps, self.fraction - 0.5
            else:
                self._continuous_age, older_weight = self.whole_steps - 1, self.fraction + 0.5
        else:
            self._continuous_age, older_weight = self.whole_steps, self.fraction
        self._continuous = np.zeros((self.n_slots, int(n_rows), int(n_continuous)))
        self._held = np.zeros((self.n_slots, int(n_rows), int(n_held)), dtype=np.int64)
        self._head = 0  # slot of the newest sample
        # Interpolation weights as one-element arrays (cheaper for numpy than Python floats).
        self._weight_newer = np.array([1.0 - older_weight])
        self._weight_older = np.array([older_weight])
        self._views()

    def _views(self) -> None:
        """Column views ``[slot][channel]`` of the buffers, so that a push is one copy per channel."""
        self._continuous_columns = [[slab[:, k] for k in range(slab.shape[1])] for slab in self._continuous]
        self._held_columns = [[slab[:, k] for k in range(slab.shape[1])] for slab in self._held]

    @property
    def n_rows(self) -> int:
        """Number of vehicles (rows)."""
        return self._continuous.shape[1]

    @property
    def exact(self) -> bool:
        """True when the delay is a whole number of steps (no interpolation)."""
        return self.fraction == 0.0

    def _slot(self, age: int) -> int:
        return (self._head - age) % self.n_slots

    def push(self, continuous, held) -> None:
        """Store the current sample of every row.

        Parameters
        ----------
        continuous : ndarray, shape (n_rows, n_continuous)
            Or a sequence of ``n_continuous`` arrays of shape ``(n_rows,)``.
        held : ndarray of int, shape (n_rows, n_held)
            Or a sequence of ``n_held`` arrays of shape ``(n_rows,)``.
        """
        head = self._head = (self._head + 1) % self.n_slots
        if isinstance(continuous, np.ndarray):
            self._continuous[head] = continuous
        else:
            for view, column in zip(self._continuous_columns[head], continuous):
                view[...] = column
        if isinstance(held, np.ndarray):
            self._held[head] = held
        else:
            for view, column in zip(self._held_columns[head], held):
                view[...] = column

    def newest(self) -> tuple[np.ndarray, np.ndarray]:
        """Views of the newest sample: continuous ``(n_rows, n_continuous)``, held ``(n_rows, n_held)``."""
        return self._continuous[self._head], self._held[self._head]

    def read(self) -> tuple[np.ndarray, np.ndarray]:
        """The samples as of ``t_now - delay`` (continuous channels ``t_now + step/2 - delay`` with ``midpoint``).

        Returns
        -------
        continuous : ndarray, shape (n_rows, n_continuous)
            Interpolated continuous channels (see the module notes).
        held : ndarray of int, shape (n_rows, n_held)
            Held channels from the sample ``ceil(delay/step)`` steps old.

        For a delay of whole steps without ``midpoint`` both are read-only
        views into the buffer, valid until the next :meth:`push`.
        """
        if self.midpoint:
            return self._read_midpoint()
        j = self.whole_steps
        newer = (self._head - j) % self.n_slots
        if self.fraction == 0.0:
            return self._continuous[newer], self._held[newer]
        older = self._slot(j + 1)
        continuous = self._weight_newer * self._continuous[newer]
        continuous += self._weight_older * self._continuous[older]
        held = self._held[older].copy()
        if self.target_channel is not None:
            switched = self._held[newer, :, self.target_channel] != held[:, self.target_channel]
            if switched.any():
                continuous[switched] = self._continuous[older][switched]
        return continuous, held

    def _read_midpoint(self) -> tuple[np.ndarray, np.ndarray]:
        j = self._continuous_age
        newer, older, held_slot = self._slot(j), self._slot(j + 1), self._slot(self._held_age)
        continuous = self._weight_newer * self._continuous[newer]
        continuous += self._weight_older * self._continuous[older]
        held = self._held[held_slot].copy()
        if self.target_channel is not None:
            c = self.target_channel
            target = held[:, c]
            switched = (self._held[newer, :, c] != target) | (self._held[older, :, c] != target)
            if np.count_nonzero(switched):
                continuous[switched] = self._continuous[held_slot][switched]
        return continuous, held

    def fill(
        self,
        rows: np.ndarray | slice,
        continuous_history: np.ndarray,
        held_history: np.ndarray,
    ) -> None:
        """Overwrite the whole history of some rows.

        Parameters
        ----------
        rows : index array or slice
            Rows to fill.
        continuous_history : ndarray, shape (n_slots, n_selected, n_continuous)
            ``continuous_history[k]`` becomes the sample ``k`` steps old now,
            i.e. ``k + 1`` steps old after the next :meth:`push`. A shape
            ``(n_selected, n_continuous)`` array is held constant over the
            whole history.
        held_history : ndarray of int, shape (n_slots, n_selected, n_held) or (n_selected, n_held)
        """
        continuous_history = np.asarray(continuous_history, dtype=float)
        held_history = np.asarray(held_history, dtype=np.int64)
        for age in range(self.n_slots):
            slot = self._slot(age)
            self._continuous[slot, rows] = (
                continuous_history[age] if continuous_history.ndim == 3 else continuous_history
            )
            self._held[slot, rows] = held_history[age] if held_history.ndim == 3 else held_history

    def sample_ages(self) -> np.ndarray:
        """Ages (s) of the stored samples, newest first: ``0, step, ..., (n_slots-1)·step``."""
        return self.step * np.arange(self.n_slots)

    def select(self, rows: np.ndarray) -> None:
        """Keep only ``rows`` (in that order), e.g. after vehicles left."""
        self._continuous = self._continuous[:, rows].copy()
        self._held = self._held[:, rows].copy()
        self._views()

    def append(self, n_new: int) -> slice:
        """Add ``n_new`` rows of zeros; returns their slice (fill them with :meth:`fill`)."""
        n_old = self.n_rows
        self._continuous = np.concatenate(
            [self._continuous, np.zeros((self.n_slots, n_new, self._continuous.shape[2]))], axis=1
        )
        self._held = np.concatenate(
            [self._held, np.zeros((self.n_slots, n_new, self._held.shape[2]), dtype=np.int64)], axis=1
        )
        self._views()
        return slice(n_old, n_old + n_new)
