"""Beat alignment of a measured waveform and of the model's beat (what a waveform target is).

A measured pressure (a rig recording, a patient monitor's export) starts anywhere in a beat,
at its own clock and with beat-to-beat variation; the model's beat starts where its
sources say. Both are cut into beats by the same rule, the hemodynamic beat rule of
circsim.hemo (`upstrokes`: the signal rising through 30 % of its range, re-armed below
10 %), so that "time since the beat's upstroke" is the common time axis:

- the measured **template** is the ensemble average of every complete beat of the record,
  each resampled at the same fractions of its own length (so beats of slightly different
  length line up at both ends), on `points` times τ_k = k·P/points, P the mean beat length;
- the **model** is sampled at the same times since its own upstroke, τ_k, over its last
  complete beat (a plain run) or its steady beat, taken as periodic (τ past the model's
  period wraps into the same beat: the model is assumed at, or near, a periodic state).

So the residual of point k is model(onset + τ_k) − template(τ_k). A model whose period
differs from P compares beats of different length: set HR to the measured rate (`rate`
says it). This module is numpy on arrays; it reads no files and runs nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from circsim.errors import UsageError

POINTS = 100  # grid points per beat: a few ms apart at 60-120 bpm


@dataclass(frozen=True)
class Template:
    """A measured beat on its time grid (seconds since the upstroke)."""

    times: tuple[float, ...]
    values: tuple[float, ...]
    period: float  # mean beat length of the record, s
    beats: int  # complete beats averaged

    @property
    def rate(self) -> float:
        """The measured heart rate, beats per minute."""
        return 60.0 / self.period


def template(t: np.ndarray, y: np.ndarray, points: int = POINTS, where: str = "") -> Template:
    """The ensemble-averaged beat of a record (see the module docstring). `where` names the
    record in errors."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    ok = np.isfinite(t) & np.isfinite(y)
    t, y = t[ok], y[ok]
    if points < 4:
        raise UsageError(f"a waveform target needs at least 4 points per beat, got {points}")
    if t.size < 3 or np.any(np.diff(t) <= 0):
        raise UsageError(f"{where}: the time axis must rise, with at least 3 points")
    from circsim.hemo import upstrokes

    onsets = upstrokes(t, y)
    if onsets.size < 2:
        raise UsageError(
            f"{where}: no complete beat found (a beat starts where the signal rises through "
            "30 % of its range; the record needs two such upstrokes)"
        )
    periods = np.diff(onsets)
    phase = np.arange(points) / points
    starts = onsets[:-1]
    beats = np.array([np.interp(a + phase * p, t, y) for a, p in zip(starts, periods, strict=True)])
    period = float(periods.mean())
    return Template(
        times=tuple(float(v) for v in phase * period),
        values=tuple(float(v) for v in beats.mean(axis=0)),
        period=period,
        beats=int(periods.size),
    )


def model_beat(t: np.ndarray, y: np.ndarray, period: float | None = None) -> tuple[float, float]:
    """(onset, length) of the model's beat: with `period` the record is one periodic beat
    (a steady beat, [0, period]) and the onset is its upstroke; without, the last complete
    beat of the record. Raises UsageError when the signal shows no beat."""
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    from circsim.hemo import upstrokes

    if period is not None:
        # four copies of the beat: the upstroke of the second has a beat either side, and the
        # levels (from the record's second half) see whole beats: over three copies they saw
        # one and a half, weighting half the beat twice, which moved the onset by ~0.3 ms
        tt = np.concatenate([t, *(t[1:] + k * period for k in (1, 2, 3))])
        yy = np.concatenate([y, y[1:], y[1:], y[1:]])
        onsets = upstrokes(tt, yy)
        inside = onsets[(onsets >= period) & (onsets < 2 * period)]
        if inside.size:
            return float(inside[0] - period), float(period)
    else:
        onsets = upstrokes(t, y)
        if onsets.size >= 2:
            return float(onsets[-2]), float(onsets[-1] - onsets[-2])
    raise UsageError("the model's waveform shows no complete beat (no upstroke through 30 %)")


def sample(
    t: np.ndarray, y: np.ndarray, onset: float, length: float, times, periodic: bool = False
) -> np.ndarray:
    """The model's signal at `times` since `onset`, wrapping over `length`; `periodic`: the
    record is one beat of that length, read cyclically (a steady beat)."""
    t = np.asarray(t, dtype=float)
    at = onset + np.mod(np.asarray(times, dtype=float), length)
    if periodic:
        at = t[0] + np.mod(at - t[0], length)
    return np.interp(at, t, np.asarray(y, dtype=float))
