"""Host <-> MCU clock mapping from TimeSync exchanges (like MAVLink TIMESYNC). Pure, no I/O.

The host sends ``TimeSync(tc1=0, ts1=host_ns)``; the MCU answers ``TimeSync(tc1=mcu_ns,
ts1=host_ns)``. With the answer's host receive time ``t4``, one exchange gives::

    rtt    = t4 - ts1                      (ns)
    offset = (ts1 + t4) / 2 - tc1          (host minus MCU, ns; exact if the path is symmetric)

The estimator keeps a window of exchanges, discards those whose RTT is well above the best
seen (they were delayed on one leg, so their offset is biased), and fits
``offset(mcu) = a + d * (mcu - mcu_ref)`` by least squares once the window spans long enough;
``d`` is the drift (the MCU clock runs ``-d`` fast relative to the host). A jump backwards
of the MCU clock (a reboot) restarts the estimate, and so does a step of the host clock
(NTP setting a Pi's clock, which has no RTC): two exchanges in a row with a round trip as
short as the best kept, whose offsets agree with each other but miss the fit by more than
``step_s``, restart it from those two. Without that the fit would take a window of
exchanges (half a minute) to move across the step, and the stamps with it.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

from skyhold.schemas.serial_protocol import TimeSync

_U32 = 1 << 32


@dataclass(frozen=True, slots=True)
class SyncSample:
    """One exchange: MCU clock (ns), host-minus-MCU offset (ns), round trip (ns)."""

    mcu_ns: int
    offset_ns: float
    rtt_ns: int


class TimeSyncEstimator:
    """Offset and drift of the MCU clock against the host clock.

    ``window``: exchanges kept; ``min_span_s``: MCU time the kept exchanges must span before
    the drift is fitted (s); ``max_rtt_s``: exchanges slower than this are ignored (s);
    ``rtt_slack_s``: an exchange is used if its RTT is within this of the best one (s);
    ``step_s``: a host clock step smaller than this is followed by the fit, a larger one
    restarts it (s).
    """

    def __init__(
        self,
        window: int = 64,
        min_span_s: float = 2.0,
        max_rtt_s: float = 0.5,
        rtt_slack_s: float = 0.002,
        step_s: float = 0.05,
    ) -> None:
        self._samples: deque[SyncSample] = deque(maxlen=window)
        self._min_span_ns = int(min_span_s * 1e9)
        self._max_rtt_ns = int(max_rtt_s * 1e9)
        self._slack_ns = int(rtt_slack_s * 1e9)
        self._step_ns = step_s * 1e9
        self._stepped: SyncSample | None = None  # a fast exchange off the fit by > step_s
        self.host_steps = 0  #: restarts after a step of the host clock (count)
        self._ref_mcu_ns = 0
        self._a = 0.0  # offset at _ref_mcu_ns (ns)
        self._d = 0.0  # d(offset)/d(mcu) (dimensionless)
        self.last_rtt_ns: int | None = None
        self.resets = 0
        self.rejected = 0

    @staticmethod
    def request(host_ns: int) -> TimeSync:
        """The request to send now (``host_ns``: host clock, ns)."""
        return TimeSync(tc1=0, ts1=host_ns)

    def reset(self) -> None:
        """Forget every exchange (after a reconnect or an MCU reboot)."""
        self._samples.clear()
        self._stepped = None
        self._a = self._d = 0.0
        self.last_rtt_ns = None

    @property
    def synced(self) -> bool:
        """True once at least one exchange has been accepted."""
        return bool(self._samples)

    def update(self, reply: TimeSync, host_rx_ns: int) -> bool:
        """Use one MCU answer received at host time ``host_rx_ns`` (ns); False if discarded."""
        rtt = host_rx_ns - reply.ts1
        if reply.tc1 <= 0 or rtt < 0 or rtt > self._max_rtt_ns:
            self.rejected += 1
            return False
        if self._samples and reply.tc1 < self._samples[-1].mcu_ns:
            self.reset()  # the MCU clock went backwards: it rebooted
            self.resets += 1
        offset = (reply.ts1 + host_rx_ns) / 2.0 - reply.tc1
        sample = SyncSample(reply.tc1, offset, rtt)
        self.last_rtt_ns = rtt
        verdict = self._step_check(sample)
        if verdict == "hold":
            return False  # kept aside until the next fast exchange confirms or clears it
        if verdict == "step":
            first = self._stepped
            self.reset()
            self.last_rtt_ns = rtt  # this exchange is still the newest one, its RTT known
            self.host_steps += 1
            if first is not None:
                self._samples.append(first)
        self._samples.append(sample)
        self._fit()
        return True

    def _step_check(self, s: SyncSample) -> str:
        """``"step"`` when ``s`` and the fast exchange held before it agree on a step of the
        host clock, ``"hold"`` for the first fast exchange off the fit, else ``"use"``."""
        if not self._samples:
            return "use"
        if s.rtt_ns > self._fast_rtt_ns():
            return "use"  # slow: the fit gives it no weight, and it says nothing of a step
        predicted = self._a + self._d * (s.mcu_ns - self._ref_mcu_ns)
        if abs(s.offset_ns - predicted) <= self._step_ns:
            self._stepped = None
            return "use"
        first, self._stepped = self._stepped, s
        if first is not None and abs(s.offset_ns - first.offset_ns) <= self._step_ns:
            return "step"
        return "hold"

    def _fast_rtt_ns(self) -> int:
        """The longest round trip (ns) of an exchange the fit uses: the best kept one plus
        ``rtt_slack_s`` or plus itself, whichever is more (needs a kept exchange)."""
        best = min(s.rtt_ns for s in self._samples)
        return best + max(self._slack_ns, best)

    def _fit(self) -> None:
        fast = self._fast_rtt_ns()
        good = [s for s in self._samples if s.rtt_ns <= fast]
        ref = good[-1].mcu_ns
        self._ref_mcu_ns = ref
        span = good[-1].mcu_ns - good[0].mcu_ns
        n = len(good)
        if n < 3 or span < self._min_span_ns:
            self._d = 0.0
            self._a = sum(s.offset_ns for s in good) / n
            return
        xs = [float(s.mcu_ns - ref) for s in good]
        ys = [s.offset_ns for s in good]
        mx, my = sum(xs) / n, sum(ys) / n
        sxx = sum((x - mx) ** 2 for x in xs)
        sxy = sum((x - mx) * (y - my) for x, y in zip(xs, ys, strict=True))
        self._d = sxy / sxx if sxx > 0 else 0.0
        self._a = my - self._d * mx

    @property
    def offset_s(self) -> float | None:
        """Host minus MCU clock at the newest exchange (s), or None before the first."""
        return self._a * 1e-9 if self._samples else None

    @property
    def drift_ppm(self) -> float | None:
        """How fast the MCU clock runs relative to the host (ppm, positive = fast), or None."""
        return -self._d * 1e6 if self._samples else None

    @property
    def rtt_s(self) -> float | None:
        """Round trip of the newest exchange (s), or None."""
        return self.last_rtt_ns * 1e-9 if self.last_rtt_ns is not None else None

    def mcu_to_host_ns(self, mcu_ns: int) -> int | None:
        """The host time (ns) of MCU time ``mcu_ns`` (ns), or None before the first exchange."""
        if not self._samples:
            return None
        return round(mcu_ns + self._a + self._d * (mcu_ns - self._ref_mcu_ns))

    def unwrap_us32(self, mcu_time_us32: int) -> int | None:
        """The full MCU time (us) of a 32-bit telemetry stamp, nearest the newest exchange."""
        if not self._samples:
            return None
        ref_us = self._samples[-1].mcu_ns // 1000
        delta = ((mcu_time_us32 - ref_us + _U32 // 2) % _U32) - _U32 // 2
        return ref_us + delta

    def telemetry_host_ns(self, mcu_time_us32: int) -> int | None:
        """Host time (ns) of a telemetry/status stamp (32-bit us), or None if not synced."""
        full_us = self.unwrap_us32(mcu_time_us32)
        return None if full_us is None else self.mcu_to_host_ns(full_us * 1000)


class StampMapper:
    """Host stamps for MCU samples that never go backwards (a slewed clock mapping).

    Each sample's target stamp is the :class:`TimeSyncEstimator` mapping of its MCU time
    (or its host receive time before the first exchange). Applying that target directly
    makes the stamps step back whenever a new exchange moves the estimate back. Instead
    the offset in use (host minus MCU) follows the target like an NTP-disciplined clock:

    * a correction toward earlier stamps is slewed at no more than ``slew_ppm`` of the MCU
      time elapsed since the previous sample (1000 ppm: 1 us per ms, so at 1 kHz the stamps
      still advance 999 us per sample and a rate computed from them is off by <= 0.1 %);
    * a correction toward later stamps of more than ``step_ns`` is applied at once (a step
      forward keeps the order); a smaller one is slewed like a backward one;
    * the MCU clock going back (a reboot) or the first sample restarts at the target,
      but never before the previous stamp: every stamp is at least 1 ns after the one
      before it.

    ``mcu_time_us32`` stamps are unwrapped against the estimator's newest exchange, or
    before the first one against the previous sample.
    """

    def __init__(self, slew_ppm: float = 1000.0, step_ns: int = 50_000_000) -> None:
        self.slew = slew_ppm * 1e-6
        self.step_ns = step_ns
        self._offset_ns: int | None = None  # integer ns: a float has 256 ns steps here
        self._last_mcu_ns = 0
        self._last_stamp = -1
        self.steps = 0  #: forward steps taken (count)
        self.restarts = 0  #: restarts after the MCU clock went back (count)

    @property
    def offset_ns(self) -> int | None:
        """The host-minus-MCU offset in use (ns), or None before the first sample."""
        return self._offset_ns

    def reset(self) -> None:
        """Forget the offset (the next sample starts at its target); order is kept."""
        self._offset_ns = None

    def full_us(self, est: TimeSyncEstimator, mcu_time_us32: int) -> int:
        """The full MCU time (us) of a 32-bit stamp."""
        full = est.unwrap_us32(mcu_time_us32)
        if full is not None:
            return full
        if self._offset_ns is None:
            return mcu_time_us32
        ref_us = self._last_mcu_ns // 1000
        return ref_us + (((mcu_time_us32 - ref_us + _U32 // 2) % _U32) - _U32 // 2)

    def stamp(self, mcu_ns: int, target_ns: int) -> int:
        """The host stamp (ns) of a sample at MCU time ``mcu_ns`` whose ideal stamp is
        ``target_ns``."""
        want = target_ns - mcu_ns
        if self._offset_ns is None or mcu_ns < self._last_mcu_ns:
            if self._offset_ns is not None:
                self.restarts += 1
            self._offset_ns = want
        else:
            error = want - self._offset_ns
            if error > self.step_ns:
                self._offset_ns = want
                self.steps += 1
            else:
                limit = int(self.slew * (mcu_ns - self._last_mcu_ns))
                self._offset_ns += max(-limit, min(limit, error))
        self._last_mcu_ns = mcu_ns
        stamp = max(mcu_ns + self._offset_ns, self._last_stamp + 1)
        self._last_stamp = stamp
        return stamp

    def map(self, est: TimeSyncEstimator, mcu_time_us32: int, rx_ns: int) -> int:
        """The stamp of a TELEMETRY/STATUS ``mcu_time_us`` received at host time ``rx_ns``."""
        mcu_ns = self.full_us(est, mcu_time_us32) * 1000
        target = est.mcu_to_host_ns(mcu_ns)
        return self.stamp(mcu_ns, rx_ns if target is None else target)
